"""The bonus interface: what the trainer adds to the env reward, computed inside the compiled rollout.

A `Bonus` is a NamedTuple of pure functions, in the shape of an optax transform:

    init(key) -> state
        The bonus's own state (detector params, replay buffer, networks, ...),
        carried in the train state and checkpointed with it.
    warmup(key, state, batch) -> state
        Called once with a rollout of the initial policy, before any update
        (Algorithm 1, lines 5-6: A_q's first fit).
    compute(state, obs, action, next_obs) -> bonus [B]
        Called inside the compiled program after each rollout's scan, on each unroll's
        T * B transitions, with the true next observations (before any auto-reset);
        `action` is the env action. `state` is fixed during a rollout.
    update(key, state, batch, update_index, hparams) -> (state, metrics)
        Called after each rollout, before the PPO epochs. `hparams` are the run's traced
        coefficients (config.HParams), so a vmapped sweep of them reaches the bonus too.

`batch` is a `BonusBatch` of arrays with any leading shape [..., dim].
The trainer learns from reward_scaling * (env_reward + bonus_scale * bonus).
"""

from __future__ import annotations

from typing import Any, Callable, Dict, NamedTuple

import jax
import jax.numpy as jnp


class BonusBatch(NamedTuple):
    obs: jax.Array       # [..., obs]
    action: jax.Array    # [..., act], env actions in [-1, 1]
    next_obs: jax.Array  # [..., obs], the true next observations
    done: jax.Array      # [...]
    reward: Any = None   # [...] the env reward, for diagnostics only (None where not given)


class Bonus(NamedTuple):
    init: Callable[[jax.Array], Any]
    warmup: Callable[[jax.Array, Any, BonusBatch], Any]
    compute: Callable[[Any, jax.Array, jax.Array, jax.Array], jax.Array]
    update: Callable[[jax.Array, Any, BonusBatch, jax.Array], tuple]


def flatten(batch: BonusBatch) -> BonusBatch:
    """[..., dim] -> [N, dim] (and [...] -> [N])."""
    return BonusBatch(batch.obs.reshape(-1, batch.obs.shape[-1]),
                      batch.action.reshape(-1, batch.action.shape[-1]),
                      batch.next_obs.reshape(-1, batch.next_obs.shape[-1]),
                      batch.done.reshape(-1),
                      None if batch.reward is None else batch.reward.reshape(-1))


def where_rewarded(prefix: str, values: jax.Array, reward: jax.Array) -> Dict[str, jax.Array]:
    """Sums of `values` and step counts over the steps with an env reward above 0 and the
    others, as metrics `prefix/rewarded_sum` ... `prefix/unrewarded_steps`; the trainer's
    chunk metrics divide them into `prefix/on_rewarded_steps` and `prefix/off_rewarded_steps`.
    On a sparse task the two say whether a quantity is larger in the reward region or out."""
    rewarded = (reward > 0).astype(jnp.float32)
    return {f"{prefix}/rewarded_sum": (values * rewarded).sum(),
            f"{prefix}/rewarded_steps": rewarded.sum(),
            f"{prefix}/unrewarded_sum": (values * (1.0 - rewarded)).sum(),
            f"{prefix}/unrewarded_steps": (1.0 - rewarded).sum()}


def zero_bonus() -> Bonus:
    """No bonus: plain PPO (and PPO after behaviour cloning)."""

    def compute(state, obs, action, next_obs):
        return jnp.zeros(obs.shape[:-1])

    def update(key, state, batch, update_index, hparams) -> tuple[Any, Dict[str, jax.Array]]:
        return state, {}

    return Bonus(init=lambda key: (), warmup=lambda key, state, batch: state,
                 compute=compute, update=update)

