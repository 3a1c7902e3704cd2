"""agpo_jax: AGPO and its contenders as one jitted JAX program.

    result = agpo_jax.train(agpo_jax.TrainConfig(env="maze"))   # see agpo_jax/api.py
    act = agpo_jax.load_policy(result.run_dir)
    config = agpo_jax.resolve(dict(env="hopper", seed=1))    # the task's preset under yours
"""

import os as _os

# MuJoCo picks its OpenGL platform once, when it is first imported (by Brax, MJX or
# Playground, long before a video is asked for), and its default needs a display. With
# none, EGL renders headless: on a GPU machine through the driver, on a CPU through Mesa.
if "MUJOCO_GL" not in _os.environ and not _os.environ.get("DISPLAY"):
    _os.environ["MUJOCO_GL"] = "egl"

from agpo_jax.api import TrainResult, load_policy, train
from agpo_jax.config import TrainConfig
from agpo_jax.resolve import resolve

__all__ = ["TrainConfig", "TrainResult", "load_policy", "resolve", "train"]
