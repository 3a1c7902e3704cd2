"""Every shipped preset builds its task's whole program.

Tracing the trainer's init and one compiled call (`jax.eval_shape`) runs every shape and
dtype check of the program that `fig5.py` and the CLI compile; XLA's own compile of it
takes minutes a task on a CPU and is left to the GPU runs. A sparse task whose preset is
its dense task's (the same shapes, another reward) is checked through the dense one.
"""

import functools
import os
import sys

import jax
import pytest

from agpo_jax import methods
from agpo_jax.config import METHOD_DEFAULTS, TrainConfig
from agpo_jax.presets import PRESETS

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                                "experiments"))
from preset_sweep import DENSE_OF  # noqa: E402

TRACED_TASKS = [t for t in PRESETS if t not in DENSE_OF]


def test_each_sparse_preset_is_its_dense_tasks():
    for sparse, dense in DENSE_OF.items():
        assert PRESETS[sparse] == PRESETS[dense], sparse


@pytest.mark.slow
@pytest.mark.parametrize("task", TRACED_TASKS)
def test_every_preset_traces_its_whole_program(task):
    # PPO everywhere; AGPO on the maze as well, whose detectors take the task's own shapes.
    for method in ["ppo"] + (["agpo"] if task == "maze" else []):
        config = TrainConfig(**{**PRESETS[task], **METHOD_DEFAULTS.get(method, {}), "env": task,
                                "method": method})
        trainer = methods.build(config)
        hparams = config.hparams()
        state = jax.eval_shape(trainer.init, jax.random.PRNGKey(0), hparams)
        after, metrics, _ = jax.eval_shape(functools.partial(trainer.step, batch=1), state, hparams)
        assert jax.tree.structure(after) == jax.tree.structure(state), task
        assert metrics["eval/episode_return"].shape == (1,), task
