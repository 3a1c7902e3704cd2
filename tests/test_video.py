"""What `--video` needs of the machine is checked before anything compiles: an ffmpeg for
.mp4 (the system's or imageio-ffmpeg's) and an OpenGL context for .mp4 and .gif."""

import os
import sys

import numpy as np
import pytest

from agpo_jax import video


def test_mp4_takes_imageio_ffmpegs_binary_where_path_has_none(tmp_path, monkeypatch):
    import shutil
    import types

    binary = tmp_path / "ffmpeg-bundled"
    binary.write_text("")
    monkeypatch.setattr(shutil, "which", lambda name, *a, **k: None)
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)  # neither: refused
    assert video.ffmpeg() is None
    with pytest.raises(video.VideoError, match="imageio-ffmpeg is not installed"):
        video.check(str(tmp_path / "v.mp4"), "halfcheetah")
    wheel = types.SimpleNamespace(get_ffmpeg_exe=lambda: str(binary))
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", wheel)
    assert video.ffmpeg() == str(binary)
    monkeypatch.setattr(video, "_check_gl", lambda path: None)
    video.check(str(tmp_path / "v.mp4"), "halfcheetah")  # no error


def test_a_machine_without_opengl_is_told_in_one_line(tmp_path, monkeypatch):
    from mujoco.rendering.classic import gl_context

    class NoOpenGL:  # as MuJoCo's placeholder where PyOpenGL is missing
        def __init__(self, *args):
            raise ImportError("Failed to import OpenGL backend (MUJOCO_GL='egl'): "
                              "No module named 'OpenGL'.")

        def __del__(self):  # a half-made context fails again when collected
            raise AttributeError("'GLContext' object has no attribute '_context'")

    unraisable = []
    monkeypatch.setattr(sys, "unraisablehook", unraisable.append)
    monkeypatch.setattr(gl_context, "GLContext", NoOpenGL)
    for suffix in (".gif", ".mp4"):
        monkeypatch.setattr(video, "ffmpeg", lambda: "/usr/bin/ffmpeg")
        with pytest.raises(video.VideoError) as info:
            video.check(str(tmp_path / f"v{suffix}"), "halfcheetah")
        text = str(info.value)
        assert "cannot open an OpenGL context" in text and "No module named 'OpenGL'" in text
        assert "\n" not in text
    assert unraisable == [] and sys.unraisablehook == unraisable.append
    video.check(str(tmp_path / "v.html"), "halfcheetah")  # Brax's viewer needs no OpenGL


def test_the_drawing_floor_outlasts_a_fast_runner():
    """HalfCheetah's 40 m floor is widened for drawing only, with its checks kept their size."""
    import mujoco

    from agpo_jax import envs

    model = video._backend(envs.make("halfcheetah"))[1].sys.mj_model
    floor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    material = model.geom_matid[floor]
    size, repeat = model.geom_size[floor].copy(), model.mat_texrepeat[material].copy()
    drawn = video._drawing_model(model)
    assert drawn.geom_size[floor, 0] == video.FLOOR_HALF_SIZE
    np.testing.assert_allclose(drawn.mat_texrepeat[material] / repeat,
                               video.FLOOR_HALF_SIZE / size[0])
    np.testing.assert_array_equal(model.geom_size[floor], size)  # the env's model is untouched


def _fake_ffmpeg(tmp_path, body: str) -> str:
    binary = tmp_path / "ffmpeg"
    binary.write_text("#!/usr/bin/env bash\n" + body)
    binary.chmod(0o755)
    return str(binary)


def test_mp4_frames_reach_ffmpeg_raw_on_its_stdin(tmp_path, monkeypatch):
    """Every frame's bytes, with the size and rate ffmpeg needs to read them back."""
    binary = _fake_ffmpeg(tmp_path, 'printf "%s\\n" "$@" > "$(dirname "${@: -1}")/args.txt"\n'
                                    'wc -c < /dev/stdin | tr -d " " > "${@: -1}"\n')
    monkeypatch.setattr(video, "ffmpeg", lambda: binary)
    images = [np.full((6, 8, 3), i, np.uint8) for i in range(7)]
    video.encode(str(tmp_path / "v.mp4"), images, fps=25.0)
    assert int((tmp_path / "v.mp4").read_text()) == 7 * 6 * 8 * 3
    args = (tmp_path / "args.txt").read_text().split("\n")
    assert args[args.index("-s") + 1] == "8x6" and args[args.index("-r") + 1] == "25"
    assert args[args.index("-pix_fmt") + 1] == "rgb24" and args[-2].endswith("v.mp4")


def test_a_failing_ffmpeg_is_told_in_one_line(tmp_path, monkeypatch):
    binary = _fake_ffmpeg(tmp_path, 'cat > /dev/null\necho "first line" >&2\n'
                                    'echo "Unknown encoder \'libx264\'" >&2\nexit 1\n')
    monkeypatch.setattr(video, "ffmpeg", lambda: binary)
    with pytest.raises(video.VideoError, match=r"ffmpeg failed \(1\): Unknown encoder 'libx264'$"):
        video.encode(str(tmp_path / "v.mp4"), [np.zeros((2, 2, 3), np.uint8)], fps=10.0)


def test_an_nvidia_egl_without_its_loader_is_named(monkeypatch):
    import ctypes.util

    reason = "PyOpenGL found no EGL library to bind to on this platform."
    monkeypatch.setattr(ctypes.util, "find_library",
                        lambda name: "libEGL_nvidia.so.0" if name == "EGL_nvidia" else None)
    assert "libglvnd" in video._gl_remedy(reason) and "LD_LIBRARY_PATH" in video._gl_remedy(reason)
    monkeypatch.setattr(ctypes.util, "find_library", lambda name: None)
    assert video._gl_remedy(reason).startswith("make video-deps")


def test_a_sampled_episode_draws_its_actions_and_the_mean_one_does_not():
    """video.record on a stand-in Playground env (a point moved by its action): the mean
    action's episode stays at the origin, a sampled one moves, with a new key each step."""
    from typing import NamedTuple

    import jax
    import jax.numpy as jnp

    class Data(NamedTuple):
        qpos: jax.Array

    class Physics(NamedTuple):
        data: Data

    class State(NamedTuple):
        obs: jax.Array
        physics: Physics
        done: jax.Array
        metrics: dict

    class Env:
        episode_length = 6
        unwrapped = type("Inner", (), {"playground_env": object()})()

        def reset(self, key):
            return State(jnp.zeros(1), Physics(Data(jnp.zeros(1))), jnp.float32(0.0),
                         {"task_reward": jnp.float32(0.0)})

        def step(self, state, action):
            qpos = state.physics.data.qpos + action
            return State(qpos, Physics(Data(qpos)), jnp.float32(0.0), {"task_reward": qpos[0]})

    def policy(obs, key=None):
        return jnp.zeros(1) if key is None else jax.random.normal(key, (1,))

    mean = video.record(Env(), policy, jax.random.PRNGKey(0))
    drawn = video.record(Env(), policy, jax.random.PRNGKey(0), sample=True)
    assert mean.qpos.shape == drawn.qpos.shape == (7, 1) and not mean.qpos.any()
    steps = np.diff(drawn.qpos[:, 0])
    assert np.all(steps != 0) and len(set(np.round(steps, 6))) == 6
