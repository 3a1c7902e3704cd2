"""AGPO's mechanism on the maze's imperfect demos (Section 4), on the main job's settings.

The shipped mix has the Table 2 composition: 1/4 of the trajectories come from
Source 1, the best; Sources 2-4 are slower or drawn into a dead end. A_q scores
the next-states the policy has visited as ordinary, so B = A_q(s') (1 - A_d(s, a))
should move to the demonstrated pairs whose next-states the policy has not visited:
when the policy has followed the weaker sources, Source 1's pairs earn more than when
it has followed Source 1, and the weaker sources' pairs less.

The mechanism is tested with calibrated scores (`calibrate_scores=true`), which spread
A_q over [0, 1]. With the detectors' raw scores, the default, the same comparison measures
1.13 (iforest) for Source 1 and 0.98 (ocsvm) for the rest: A_q's raw scores span too
little to move the bonus between sources (experiments/results/agpo_ablations.md).

This replaced an end-to-end test (3 seeds: AGPO's mean final return above POfD's and
PPO's). That claim rested on one seed reaching the goal, and on a second CPU model
one of POfD's seeds reached it too, so the test failed with the code unchanged
(experiments/results/maze.md).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from agpo_jax.bonuses import BonusBatch, make_agpo_bonus
from agpo_jax.config import TrainConfig
from agpo_jax.demos import resolve_demos
from agpo_jax.presets import preset


@pytest.mark.parametrize("detector", ["iforest", "ocsvm"])
def test_agpo_bonus_moves_to_the_demos_the_policy_has_not_followed(detector):
    config = TrainConfig(**{**preset("maze"), "env": "maze", "method": "agpo", "detector": detector,
                            "calibrate_scores": True})
    demos = resolve_demos(config, 2, 2)
    assert list(demos.source_counts()) == [5, 5, 5, 5]
    obs, action, next_obs, source = demos.transitions()
    best = source == 0
    bonus = make_agpo_bonus(config, demos.pairs(), 2)
    start = jax.jit(bonus.init)(jax.random.PRNGKey(0))
    warmup = jax.jit(bonus.warmup)

    def mean_bonus_after_visiting(visited):
        """A_q fitted on next_obs[visited]; returns B's mean on Source 1's pairs and on the rest's."""
        states = jnp.asarray(next_obs[visited])
        n = states.shape[0]
        visits = BonusBatch(obs=states, action=jnp.zeros((n, 2)), next_obs=states, done=jnp.zeros(n))
        state = warmup(jax.random.PRNGKey(1), start, visits)
        b = np.asarray(bonus.compute(state, jnp.asarray(obs), jnp.asarray(action),
                                     jnp.asarray(next_obs)))
        return b[best].mean(), b[~best].mean()

    best_after_weaker, weaker_after_weaker = mean_bonus_after_visiting(~best)
    best_after_best, weaker_after_best = mean_bonus_after_visiting(best)
    # experiments/analysis/by_source.py, 4 keys per detector: ratios 1.56-1.98 for
    # Source 1, 1.31-2.32 for the rest.
    assert best_after_weaker > 1.2 * best_after_best, (best_after_weaker, best_after_best)
    assert weaker_after_best > 1.2 * weaker_after_weaker, (weaker_after_best, weaker_after_weaker)
