"""Scripted maze demonstrators of four distinct qualities (the paper's Sources 1-4).

Each follows its own waypoints with its own speed and action noise. As in the
paper's Fig. 2, the weaker sources are not just slower: they are drawn to a
dead end under the bar (the direct line towards the goal), and only the better
of them recover and take the route round the bar's end.

  Source 1: the route round the bar at full speed         - the shortest path.
  Source 2: tries the dead end first, then the route      - slower.
  Source 3: lingers in the dead end, then the route, slow - often out of time.
  Source 4: wanders in the dead end                        - never reaches the goal.

Together they mislead: most demonstrated pairs lie in the dead end. Rollouts
are pure JAX (one `lax.scan` per trajectory, vmapped).
"""

from __future__ import annotations

from typing import NamedTuple, Tuple

import jax
import jax.numpy as jnp
import numpy as np

from agpo_jax.demos.dataset import Demos, from_trajectories
from agpo_jax.envs.maze import ROUTES, Maze

_DEAD_END = ((15.0, 36.0), (55.0, 36.0), (25.0, 30.0))


class Demonstrator(NamedTuple):
    name: str
    speed: float
    noise: float
    waypoints: Tuple[Tuple[float, float], ...]  # None-free; the last one is held


_ROUTE = ROUTES["u_maze"][1:]
SOURCES = (
    Demonstrator("scripted: the route at full speed", 1.0, 0.1, _ROUTE),
    Demonstrator("scripted: dead end first, then the route", 0.5, 0.2, _DEAD_END[:2] + _ROUTE),
    Demonstrator("scripted: lingers in the dead end, then the route, slow", 0.4, 0.3,
                 _DEAD_END + _DEAD_END[:2] + _ROUTE),
    Demonstrator("scripted: wanders in the dead end", 0.5, 0.3, _DEAD_END * 4),
)


def rollout(maze: Maze, demonstrator: Demonstrator, key: jax.Array):
    """One trajectory. Returns obs [T, 2], actions [T, 2], rewards [T], alive mask [T]."""
    route = jnp.asarray(demonstrator.waypoints, jnp.float32)
    key_reset, key_noise = jax.random.split(key)
    state = maze.reset(key_reset)

    def step(carry, key_step):
        state, waypoint, alive = carry
        pos = state.physics
        target = route[waypoint]
        waypoint = jnp.where(jnp.linalg.norm(target - pos) < 4.0,
                             jnp.minimum(waypoint + 1, len(route) - 1), waypoint)
        direction = route[waypoint] - pos
        direction = direction / jnp.maximum(jnp.linalg.norm(direction), 1e-6)
        action = demonstrator.speed * direction + demonstrator.noise * jax.random.normal(key_step, (2,))
        action = jnp.clip(action, -1.0, 1.0)
        next_state = maze.step(state, action)
        out = (state.obs, action, next_state.reward, alive)
        return (next_state, waypoint, alive * (1.0 - next_state.done)), out

    init = (state, jnp.zeros((), jnp.int32), jnp.ones(()))
    _, (obs, actions, rewards, alive) = jax.lax.scan(
        step, init, jax.random.split(key_noise, maze.episode_length))
    return obs, actions, rewards, alive


def make_pool(per_source: int = 20, seed: int = 0, maze: Maze | None = None) -> Demos:
    """`per_source` trajectories from each of the four sources on the u_maze, as one dataset."""
    maze = maze or Maze(layout="u_maze")
    obs_list, action_list, source_list, return_list = [], [], [], []
    stats = []
    for s, demonstrator in enumerate(SOURCES):
        keys = jax.random.split(jax.random.PRNGKey(seed * 100 + s), per_source)
        obs, actions, rewards, alive = jax.vmap(lambda k: rollout(maze, demonstrator, k))(keys)
        obs, actions, rewards, alive = map(np.asarray, (obs, actions, rewards, alive))
        returns = (rewards * alive).sum(1)
        for i in range(per_source):
            n = int(alive[i].sum())
            obs_list.append(obs[i, :n])
            action_list.append(actions[i, :n])
            source_list.append(s)
            return_list.append(float(returns[i]))
        stats.append({"name": demonstrator.name, "mean_return": float(returns.mean()),
                      "std_return": float(returns.std()), "episodes": per_source})
    header = {"env": "maze", "layout": maze.layout, "sources": stats,
              "made_by": "agpo_jax.demos.maze.make_pool", "seed": seed}
    return from_trajectories(obs_list, action_list, source_list, return_list, header)
