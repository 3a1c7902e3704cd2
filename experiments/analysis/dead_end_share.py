"""The share of each maze demo source's steps spent under the bar (the dead end).

"Under the bar" is below the u_maze bar and above the route's first turn (y = 20,
so off the route's lower leg), with x short of the bar's right end. Observations
are positions scaled by 1/SIZE.
Run from the repository root: python experiments/analysis/dead_end_share.py
Its output is experiments/results/maze_bonus/dead_end_share.txt.
"""
import numpy as np

from agpo_jax.config import TrainConfig
from agpo_jax.demos import resolve_demos
from agpo_jax.envs.maze import LAYOUTS, ROUTES, SIZE
from agpo_jax.presets import preset

(_, bar_y_min, bar_x_max, _), = LAYOUTS["u_maze"]
route_turn_y = ROUTES["u_maze"][1][1]
d = resolve_demos(TrainConfig(**{**preset("maze"), "env": "maze", "method": "agpo"}), 2, 2)
x, y = SIZE * d.obs[:, 0], SIZE * d.obs[:, 1]
under_bar = (y > route_turn_y) & (y < bar_y_min) & (x < bar_x_max)
print("steps per source", np.bincount(d.source).tolist())
print("share under the bar by source", [round(float(under_bar[d.source == s].mean()), 3) for s in range(4)])
