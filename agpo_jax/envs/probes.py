"""Probe environments with known answers, for testing the learner (after Andy Jones' probes).

  ConstantReward: one observation, reward 1 each step, fixed length L. Its value
      at step t is sum_{k<L-t} gamma^k, known in closed form.
  TargetAction: reward -|a - target(obs)|^2 for a one-step episode. The optimal
      policy mean is target(obs) = 0.5 * sign(obs).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from agpo_jax.envs.base import Env, State


class ConstantReward(Env):
    observation_size = 1
    action_size = 1

    def __init__(self, length: int = 10):
        self.length = length
        self.episode_length = length

    def reset(self, key):
        zero = jnp.zeros(())
        return State(physics=jnp.zeros((), jnp.int32), obs=jnp.ones(1), reward=zero, done=zero,
                     metrics={"task_reward": zero})

    def step(self, state, action):
        t = state.physics + 1
        reward = jnp.ones(())
        # The episode ends by time-out only, through the EpisodeWrapper's truncation.
        return state.replace(physics=t, reward=reward, done=jnp.zeros(()),
                             metrics={"task_reward": reward})


class TargetAction(Env):
    observation_size = 1
    action_size = 1
    episode_length = 1

    def reset(self, key):
        obs = jnp.where(jax.random.bernoulli(key), 1.0, -1.0)[None]
        zero = jnp.zeros(())
        return State(physics=obs, obs=obs, reward=zero, done=zero, metrics={"task_reward": zero})

    def step(self, state, action):
        target = 0.5 * state.obs
        reward = -jnp.sum((action - target) ** 2)
        return state.replace(reward=reward, done=jnp.ones(()), metrics={"task_reward": reward})
