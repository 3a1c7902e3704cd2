"""The method's claim on the maze, within CI's budget (Section 5.3, on a pure-JAX task).

The shipped mixed demos have the Table 2 composition: 1/4 of the trajectories
come from Source 1, which takes the route round the bar; the other sources are
drawn into a dead end. Over 3 vmapped seeds, at the maze preset's budget (the
main job's settings), AGPO's mean final return must beat POfD's and PPO's.
"""

import jax
import numpy as np
import pytest

from agpo_jax.config import TrainConfig
from agpo_jax.methods import build
from agpo_jax.presets import preset

SEEDS = 3


def final_returns(method: str) -> np.ndarray:
    config = TrainConfig(**{**preset("maze"), "env": "maze", "method": method})
    trainer = build(config)
    keys = jax.random.split(jax.random.PRNGKey(config.seed), SEEDS)
    _, metrics = jax.jit(jax.vmap(trainer.train, in_axes=(0, None)))(keys, config.hparams())
    return np.asarray(metrics["eval/task_return"][:, -1])


@pytest.mark.slow
def test_agpo_beats_pofd_and_ppo_with_imperfect_demos():
    agpo, pofd, ppo = (final_returns(m) for m in ("agpo", "pofd", "ppo"))
    print(f"final returns over {SEEDS} seeds: agpo {agpo}, pofd {pofd}, ppo {ppo}")
    assert agpo.mean() > pofd.mean(), (agpo, pofd)
    assert agpo.mean() > ppo.mean(), (agpo, ppo)
