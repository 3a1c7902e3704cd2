"""A continuous 2-D maze after the paper's Fig. 3, in pure JAX.

The arena is 100 x 100. The agent starts near the lower-left entrance and must
reach the goal disc beyond the walls. Walls are axis-aligned boxes
thicker than one move, so a step can't tunnel through them. A move is applied
along x, then along y; a component that would end inside a wall or outside the
arena is dropped, so the agent slides along walls.

Reward: `goal_reward` on reaching the goal (the episode ends there) and
`-step_cost` on every step, so that faster demonstrators earn clearly more.
Observation: the position divided by 100, [2]. Action: a move in [-1, 1]^2,
scaled by `max_move`.

Layouts:
  "u_maze" (default): a bar from the left wall hides the goal (upper left) from the
      entrance (lower left); the route goes right, up past the bar's end, and back left.
  "s_maze": two bars force an S-shaped route to the upper-right goal.
  "open": no walls, goal upper right; the quick sanity task for PPO.
"""

from __future__ import annotations

from typing import Tuple

import jax
import jax.numpy as jnp
import numpy as np

from agpo_jax.envs.base import Env, State

SIZE = 100.0
LAYOUTS = {
    # (x_min, y_min, x_max, y_max) per wall
    "u_maze": ((0.0, 42.0, 70.0, 52.0),),
    "s_maze": ((0.0, 30.0, 70.0, 38.0), (30.0, 62.0, 100.0, 70.0)),
    "open": (),
}
GOALS = {"u_maze": (10.0, 90.0), "s_maze": (92.0, 92.0), "open": (92.0, 92.0)}
# Waypoints through the S-shaped route, used by the scripted demonstrators.
ROUTES = {
    "u_maze": ((8.0, 8.0), (85.0, 20.0), (85.0, 72.0), (10.0, 90.0)),
    "s_maze": ((8.0, 8.0), (85.0, 15.0), (85.0, 50.0), (15.0, 50.0), (15.0, 85.0), (92.0, 92.0)),
    "open": ((8.0, 8.0), (92.0, 92.0)),
}


class Maze(Env):
    observation_size = 2
    action_size = 2

    def __init__(self, layout: str = "u_maze", episode_length: int = 300, max_move: float = 3.0,
                 goal: Tuple[float, float] | None = None, goal_radius: float = 6.0,
                 start: Tuple[float, float] = (8.0, 8.0), start_noise: float = 1.0,
                 goal_reward: float = 10.0, step_cost: float = 0.01):
        if layout not in LAYOUTS:
            raise ValueError(f"unknown maze layout {layout!r}; choose one of {sorted(LAYOUTS)}.")
        self.layout = layout
        self.episode_length = episode_length
        self.max_move = max_move
        self.walls = jnp.asarray(np.array(LAYOUTS[layout], np.float32).reshape(-1, 4))
        self.goal = jnp.asarray(goal or GOALS[layout], jnp.float32)
        self.goal_radius = goal_radius
        self.start = jnp.asarray(start, jnp.float32)
        self.start_noise = start_noise
        self.goal_reward = goal_reward
        self.step_cost = step_cost

    def blocked(self, pos: jax.Array) -> jax.Array:
        """True where `pos` [..., 2] lies outside the arena or inside a wall."""
        outside = jnp.any((pos < 0.0) | (pos > SIZE), axis=-1)
        x, y = pos[..., None, 0], pos[..., None, 1]
        w = self.walls
        inside = (x >= w[:, 0]) & (x <= w[:, 2]) & (y >= w[:, 1]) & (y <= w[:, 3])
        return outside | jnp.any(inside, axis=-1)

    def at_goal(self, pos: jax.Array) -> jax.Array:
        return jnp.linalg.norm(pos - self.goal, axis=-1) <= self.goal_radius

    def reset(self, key: jax.Array) -> State:
        pos = self.start + jax.random.uniform(key, (2,), minval=-1.0, maxval=1.0) * self.start_noise
        zero = jnp.zeros(())
        return State(physics=pos, obs=pos / SIZE, reward=zero, done=zero,
                     metrics={"task_reward": zero})

    def step(self, state: State, action: jax.Array) -> State:
        pos = state.physics
        move = jnp.clip(action, -1.0, 1.0) * self.max_move
        # Move along x, then along y: a blocked component is dropped, so the agent slides along walls.
        for axis in range(2):
            proposal = pos.at[axis].add(move[axis])
            pos = jnp.where(self.blocked(proposal), pos, proposal)
        reached = self.at_goal(pos)
        reward = jnp.where(reached, self.goal_reward, 0.0) - self.step_cost
        done = reached.astype(jnp.float32)
        return state.replace(physics=pos, obs=pos / SIZE, reward=reward, done=done,
                             metrics={"task_reward": reward})
