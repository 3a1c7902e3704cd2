"""The method's claim on the maze, within CI's budget (Section 5.3, on a pure-JAX task).

The shipped mixed demos have the Table 2 composition: 1/4 of the trajectories
come from Source 1, which takes the route round the bar; the other sources are
drawn into a dead end. Over 3 vmapped seeds, at the maze preset's budget (the
main job's settings), AGPO's mean final return must beat POfD's and PPO's.

The three runs are long programs, so they run in a subprocess (this file as a script)
compiled at XLA's default optimisation level, as a user's run is, not at the suite's
fast-compile level (tests/conftest.py).
"""

import json
import os
import sys

import numpy as np
import pytest

SEEDS = 3
METHODS = ("agpo", "pofd", "ppo")


def final_returns(method: str):
    import jax

    from agpo_jax.config import TrainConfig
    from agpo_jax.methods import build
    from agpo_jax.presets import preset

    config = TrainConfig(**{**preset("maze"), "env": "maze", "method": method})
    trainer = build(config)
    keys = jax.random.split(jax.random.PRNGKey(config.seed), SEEDS)
    _, metrics = jax.jit(jax.vmap(trainer.train, in_axes=(0, None)))(keys, config.hparams())
    return np.asarray(metrics["eval/task_return"][:, -1]).tolist()


@pytest.mark.slow
def test_agpo_beats_pofd_and_ppo_with_imperfect_demos():
    # Imported here, not at the top: the script run below must not load conftest, which
    # would set the suite's fast-compile flag in it.
    from conftest import default_xla_env, run_for_result

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    returns = run_for_result([sys.executable, os.path.abspath(__file__)], default_xla_env(),
                             1800, cwd=root)
    agpo, pofd, ppo = (np.asarray(returns[m]) for m in METHODS)
    print(f"final returns over {SEEDS} seeds: agpo {agpo}, pofd {pofd}, ppo {ppo}")
    assert agpo.mean() > pofd.mean(), (agpo, pofd)
    assert agpo.mean() > ppo.mean(), (agpo, ppo)


if __name__ == "__main__":
    print("RESULT " + json.dumps({m: final_returns(m) for m in METHODS}))
