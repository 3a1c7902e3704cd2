"""The environment interface every agpo_jax task follows.

An env has `reset(key) -> State`, `step(state, action) -> State`,
`observation_size`, `action_size` and `episode_length`. Actions live in
[-1, 1]^action_size. `State.metrics["task_reward"]` is the per-step reward the
paper scores a task on: the env reward itself for dense tasks, the dense
reward for the sparse variants.
"""

from __future__ import annotations

from typing import Any, Dict

import jax
from flax import struct


@struct.dataclass
class State:
    """One env's state (or a batch of them, with a leading [B] axis on every leaf).

    physics: the backend's own state (a Brax/Playground state, or maze position).
    obs:     [obs] observation to act on (after an auto-reset, the new episode's).
    reward:  [] reward of the last step.
    done:    [] the last step ended the episode (terminated or truncated).
    metrics: per-step scalars, at least "task_reward".
    info:    bookkeeping added by wrappers: "steps", "truncation", "final_obs", ...
    """

    physics: Any
    obs: jax.Array
    reward: jax.Array
    done: jax.Array
    metrics: Dict[str, jax.Array] = struct.field(default_factory=dict)
    info: Dict[str, Any] = struct.field(default_factory=dict)


class Env:
    """Base class; subclasses set the three sizes and implement reset/step."""

    observation_size: int
    action_size: int
    episode_length: int = 1000

    def reset(self, key: jax.Array) -> State:
        raise NotImplementedError

    def step(self, state: State, action: jax.Array) -> State:
        raise NotImplementedError

    @property
    def unwrapped(self) -> "Env":
        return self


def from_backend(inner, previous: "State | None" = None) -> State:
    """Wraps a Brax or Playground state (obs, reward, done fields) as ours, keeping our info."""
    info = {} if previous is None else previous.info
    return State(physics=inner, obs=inner.obs, reward=inner.reward, done=inner.done,
                 metrics={"task_reward": inner.reward}, info=info)
