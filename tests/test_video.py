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
