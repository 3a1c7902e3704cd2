"""AGPO's bonus on the maze demos, by source (the main job's settings, both detectors).

For each detector and 4 keys: the mean of 1 - A_d(s, a) over each source's pairs, then
the mean of B = A_q(s') (1 - A_d(s, a)) over Source 1's pairs and over the others',
with A_q fitted on the next-states of Sources 2-4 and, apart, on Source 1's.
Run from the repository root: python experiments/analysis/by_source.py
Its output is experiments/results/maze_bonus/by_source.txt.
"""
import jax
import jax.numpy as jnp
import numpy as np

from agpo_jax.bonuses import BonusBatch, make_agpo_bonus
from agpo_jax.bonuses.agpo import make_detector, score_standardized
from agpo_jax.config import TrainConfig
from agpo_jax.demos import resolve_demos
from agpo_jax.presets import preset

for det in ("iforest", "ocsvm"):
    config = TrainConfig(**{**preset("maze"), "env": "maze", "method": "agpo", "detector": det})
    d = resolve_demos(config, 2, 2)
    obs, act, nxt, src = d.transitions()
    print(det, "pairs per source", np.bincount(d.source).tolist(), "returns", d.source_returns().round(2).tolist())
    bonus = make_agpo_bonus(config, d.pairs(), 2)
    for key in range(4):
        st0 = bonus.init(jax.random.PRNGKey(key))
        a_d = np.asarray(score_standardized(make_detector(config), st0.demo_detector, jnp.asarray(d.pairs())))
        out = []
        for mask in (src > 0, src == 0):
            x = jnp.asarray(nxt[mask]); n = x.shape[0]
            st = bonus.warmup(jax.random.PRNGKey(100 + key), st0, BonusBatch(obs=x, action=jnp.zeros((n, 2)), next_obs=x, done=jnp.zeros(n)))
            B = np.asarray(bonus.compute(st, jnp.asarray(obs), jnp.asarray(act), jnp.asarray(nxt)))
            out.append((B[src == 0].mean(), B[src > 0].mean()))
        (a1, a2), (b1, b2) = out
        print(f"  key {key}: 1-A_d by source", [round(float(1 - a_d[d.source == s].mean()), 3) for s in range(4)],
              "| A_q on 2-4: B src1 %.3f rest %.3f | A_q on 1: B src1 %.3f rest %.3f | ratios %.2f %.2f"
              % (a1, a2, b1, b2, a1 / b1, b2 / a2))
