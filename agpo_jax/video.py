"""Videos of a policy on the MuJoCo tasks, as Brax and Playground users make them.

    frames = video.record(env, policy, key)              # one episode of the mean action
    frames = video.record(env, policy, key, sample=True) # drawn actions: policy(obs, key)
    video.write("run.mp4", env, frames)                  # or .gif, or .html (Brax tasks)

`.mp4` and `.gif` are drawn by MuJoCo's renderer from each step's qpos (with
`MUJOCO_GL=egl` on a GPU machine; on a CPU, Mesa's EGL or `MUJOCO_GL=osmesa`;
`make video-deps` installs OSMesa and EGL from Debian's packages, and imageio-ffmpeg).
`.mp4` is encoded by ffmpeg (the one on PATH, else imageio-ffmpeg's), fed raw frames on
its standard input, `.gif` by Pillow. `.html` is Brax's own viewer
(`brax.io.html.render`), which needs no OpenGL here (the page loads Brax's viewer script
from a CDN when opened). `check(path, env_name)` says what
cannot work before anything is compiled.
"""

from __future__ import annotations

import copy
import os
import shutil
import subprocess
import sys
from typing import Any, Callable, List, NamedTuple, Optional

import numpy as np

SUFFIXES = (".mp4", ".gif", ".html")


class VideoError(ValueError):
    """A video that cannot be made here, in one line."""


class Episode(NamedTuple):
    """One recorded episode: what the renderers need of each step, host arrays."""

    qpos: np.ndarray            # [T, nq]
    pipeline: Optional[Any]     # Brax tasks: the pipeline states, leaves [T, ...]
    task_return: float


def _backend(env):
    """('brax', brax_env) or ('playground', playground_env) for a MuJoCo task, else None."""
    inner = env.unwrapped
    inner = getattr(inner, "dense", inner)  # the sparse variants wrap their dense task
    if hasattr(inner, "brax_env"):
        return "brax", inner.brax_env
    if hasattr(inner, "playground_env"):
        return "playground", inner.playground_env
    return None


def check(path: str, env_name: str) -> None:
    """Raises VideoError if `path` cannot be written for `env_name` on this machine."""
    suffix = os.path.splitext(path)[1].lower()
    if suffix not in SUFFIXES:
        raise VideoError(f"--video {path}: give a file ending in {', '.join(SUFFIXES)}")
    if env_name.startswith("maze"):
        raise VideoError(f"--video: the maze has no 3-D model; draw its paths with --picture FILE.png")
    from agpo_jax.envs.dm_control import PLAYGROUND_NAMES

    playground = env_name.startswith("playground:") or env_name in PLAYGROUND_NAMES
    if suffix == ".html" and playground:
        raise VideoError(f"--video {path}: Brax's HTML viewer shows Brax tasks only; "
                         f"{env_name} is a Playground task: give .mp4 or .gif")
    if suffix == ".mp4" and ffmpeg() is None:
        raise VideoError(f"--video {path}: ffmpeg is not on PATH and imageio-ffmpeg is not "
                         f"installed (make video-deps installs it); or give a .gif")
    if suffix in (".mp4", ".gif"):
        _check_gl(path)
    folder = existing = os.path.dirname(os.path.abspath(path))
    while not os.path.isdir(existing):  # the folders still to be made go where this one is
        existing = os.path.dirname(existing)
    if not os.access(existing, os.W_OK):
        raise VideoError(f"--video {path}: {folder} is not writable")


def ffmpeg() -> Optional[str]:
    """The ffmpeg that .mp4 is encoded with: the one on PATH, else the binary the
    imageio-ffmpeg wheel ships (which needs no system package)."""
    found = shutil.which("ffmpeg")
    if found is None:
        try:
            import imageio_ffmpeg
        except ImportError:
            return None
        found = imageio_ffmpeg.get_ffmpeg_exe()
    return found


def _check_gl(path: str) -> None:
    """Opens and frees a tiny OpenGL context, so that a machine without one is told so
    before a policy is trained or rolled out rather than after."""
    backend = os.environ.get("MUJOCO_GL", "(unset)")
    reason, hook = None, sys.unraisablehook
    sys.unraisablehook = lambda unraisable: None  # a half-made context's __del__ raises too
    try:
        from mujoco.rendering.classic import gl_context  # the class mujoco.Renderer uses

        context = gl_context.GLContext(8, 8)
        context.make_current()
        context.free()
    except Exception as error:  # ImportError, RuntimeError, mujoco.FatalError: all one line
        reason = " ".join(str(error).split()) or type(error).__name__
    finally:
        sys.unraisablehook = hook
    if reason is not None:  # raised here, so the failed context is gone with its traceback
        raise VideoError(f"--video {path}: MuJoCo cannot open an OpenGL context "
                         f"(MUJOCO_GL={backend}): {reason}; {_gl_remedy(reason)}")


def _gl_remedy(reason: str) -> str:
    """What to do about a failed context. A GPU machine whose driver brings its EGL
    (libEGL_nvidia.so.0) but not libglvnd's libEGL.so.1, the loader PyOpenGL binds to, needs
    only that loader (Debian's libegl1 and libglvnd0)."""
    import ctypes.util

    if "EGL" in reason and ctypes.util.find_library("EGL_nvidia"):
        return ("the NVIDIA driver's EGL is here without libglvnd's loader: install libegl1 "
                "(make video-deps), or put its libEGL.so.1 and libGLdispatch.so.0 on "
                "LD_LIBRARY_PATH")
    return "make video-deps installs EGL and OSMesa, or give .html for a Brax task"


def recorder(env, act: Callable, length: Optional[int] = None) -> Callable:
    """A jitted (params, key) -> Episode: one episode of act(params, obs, key) on a fresh
    env, `key` a fresh one each step (an act that samples draws with it).

    Taking the parameters as an argument lets a training run record after many evals
    with one compile."""
    import jax
    import jax.numpy as jnp

    backend = _backend(env)
    if backend is None:
        raise VideoError("this env has no MuJoCo model to render")
    brax = backend[0] == "brax"
    length = int(length or env.episode_length)

    def qpos(physics):
        return physics.pipeline_state.q if brax else physics.data.qpos

    @jax.jit
    def run(params, key):
        state = env.reset(key)

        def step(carry, key):
            state, alive, total = carry
            state = env.step(state, act(params, state.obs, key))
            total = total + alive * state.metrics["task_reward"]
            pipeline = state.physics.pipeline_state if brax else None
            return (state, alive * (1.0 - state.done), total), (qpos(state.physics), alive, pipeline)

        first = qpos(state.physics)
        (_, _, total), (path, alive, pipeline) = jax.lax.scan(
            step, (state, jnp.float32(1.0), jnp.float32(0.0)),
            jax.random.split(jax.random.fold_in(key, 1), length))
        return jnp.concatenate([first[None], path]), alive, pipeline, total

    def episode(params, key) -> Episode:
        path, alive, pipeline, total = jax.device_get(run(params, key))
        steps = 1 + int(np.asarray(alive).sum())  # the first state, then each step taken alive
        if pipeline is not None:
            pipeline = jax.tree.map(lambda x: x[:steps - 1], pipeline)
        return Episode(np.asarray(path[:steps]), pipeline, float(total))

    return episode


def record(env, policy: Callable, key, length: Optional[int] = None,
           sample: bool = False) -> Episode:
    """One episode of `policy` (obs -> action, jittable) on a fresh env, until it ends; with
    `sample`, of its drawn actions (policy(obs, key))."""
    act = (lambda _, obs, k: policy(obs, k)) if sample else (lambda _, obs, k: policy(obs))
    return recorder(env, act, length)(None, key)


def _camera(model, camera: Optional[str]):
    """The named camera; else a tracking one ("track") if the model has it; else the free one."""
    import mujoco

    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(model.ncam)]
    if camera is not None:
        if camera not in names:
            raise VideoError(f"--camera {camera}: the model's cameras are {names or 'none'}")
        return camera
    return "track" if "track" in names else -1


FLOOR_HALF_SIZE = 2000.0  # metres: more than a 1000-step episode at a runner's speed


def _drawing_model(model):
    """A copy of `model` whose finite floor planes reach FLOOR_HALF_SIZE, their texture
    scaled to keep its squares' size. HalfCheetah's floor is 40 m across its half-size, which
    a good policy leaves within seconds; past it the runner would float in grey. Only the
    drawing uses the copy: the frames' poses come from the recorded episode."""
    import mujoco

    model = copy.deepcopy(model)
    planes = np.flatnonzero((model.geom_type == mujoco.mjtGeom.mjGEOM_PLANE)
                            & (model.geom_size[:, 0] > 0)
                            & (model.geom_size[:, 0] < FLOOR_HALF_SIZE))
    for geom in planes:
        factor = FLOOR_HALF_SIZE / model.geom_size[geom, 0]
        model.geom_size[geom, :2] *= factor
        material = model.geom_matid[geom]
        only_this_floor = (model.geom_matid == material).sum() == 1
        if material >= 0 and only_this_floor and not model.mat_texuniform[material]:
            model.mat_texrepeat[material] *= factor
    return model


def frames(env, episode: Episode, height: int = 240, width: int = 320,
           camera: Optional[str] = None) -> List[np.ndarray]:
    """[H, W, 3] uint8 images, one per recorded step, by MuJoCo's renderer."""
    import mujoco

    kind, inner = _backend(env)
    model = _drawing_model(inner.sys.mj_model if kind == "brax" else inner.mj_model)
    renderer = mujoco.Renderer(model, height=height, width=width)
    view = _camera(model, camera)
    data = mujoco.MjData(model)
    images = []
    for qpos in episode.qpos:
        data.qpos[:] = qpos
        mujoco.mj_forward(model, data)
        renderer.update_scene(data, camera=view)
        images.append(renderer.render().copy())
    renderer.close()
    return images


def write(path: str, env, episode: Episode, fps: Optional[float] = None, **render) -> str:
    """Writes the episode as `path` (.mp4, .gif or .html) and returns it."""
    kind, inner = _backend(env)
    suffix = os.path.splitext(path)[1].lower()
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    if suffix == ".html":
        import jax
        from brax.io import html

        count = len(jax.tree.leaves(episode.pipeline)[0])
        states = [jax.tree.map(lambda x: x[i], episode.pipeline) for i in range(count)]
        with open(path, "w") as f:
            f.write(html.render(inner.sys, states, colab=False))
        return path
    dt = float(inner.dt)
    fps = fps or 1.0 / dt
    images = frames(env, episode, **render)
    if suffix == ".gif":
        from PIL import Image

        pictures = [Image.fromarray(image) for image in images]
        pictures[0].save(path, save_all=True, append_images=pictures[1:],
                         duration=int(round(1000 / fps)), loop=0)
        return path
    encode(path, images, fps)
    return path


def encode(path: str, images: List[np.ndarray], fps: float) -> None:
    """Writes [H, W, 3] uint8 `images` as an H.264 mp4 by piping them to ffmpeg, which is
    all mp4 needs (no Python video package, whose imports can pull in more)."""
    height, width = images[0].shape[:2]
    command = [ffmpeg() or "ffmpeg", "-y", "-loglevel", "error", "-f", "rawvideo",
               "-pix_fmt", "rgb24", "-s", f"{width}x{height}", "-r", f"{fps:g}", "-i", "-",
               "-an", "-vcodec", "libx264", "-pix_fmt", "yuv420p", "-crf", "20", path]
    try:
        done = subprocess.run(command, input=b"".join(np.ascontiguousarray(image, np.uint8)
                                                      .tobytes() for image in images),
                              capture_output=True)
    except OSError as error:
        raise VideoError(f"--video {path}: cannot run ffmpeg ({error})") from None
    if done.returncode:
        lines = done.stderr.decode(errors="replace").strip().splitlines() or ["no message"]
        raise VideoError(f"--video {path}: ffmpeg failed ({done.returncode}): {lines[-1]}")
