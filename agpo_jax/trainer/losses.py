"""PPO's loss as a plain function (Schulman et al. 2017, Eq. 9), as Brax keeps losses.py.

    loss, metrics = ppo_loss(params, networks, obs, batch, advantages, targets, hparams, key)

L = -E[min(r A, clip(r, 1 - eps, 1 + eps) A)] + c_v * 0.5 E[(V(s) - V_target)^2] - c_e * H[pi],
with the advantages normalised per minibatch.
"""

from __future__ import annotations

from typing import Any, Callable, Dict, NamedTuple, Tuple

import jax
import jax.numpy as jnp

from agpo_jax.nn import networks


class LossNetworks(NamedTuple):
    policy_apply: Callable[[Any, jax.Array], jax.Array]
    value_apply: Callable[[Any, jax.Array], jax.Array]
    # "resample": the entropy's one-sample estimate at a fresh reparameterised sample
    # (Brax's loss), so the tanh term gets a gradient too; "rollout": at the stored raw action.
    entropy_estimator: str = "resample"
    # Normalise the advantages per minibatch (mean 0, std 1), as PPO usually does. With a
    # sparse reward that is 0 everywhere this makes the update's size independent of beta.
    normalize_advantages: bool = True


def ppo_loss(params: Dict[str, Any], nets: LossNetworks, obs: jax.Array, raw_action: jax.Array,
             old_log_prob: jax.Array, advantages: jax.Array, targets: jax.Array, hparams,
             key: jax.Array) -> Tuple[jax.Array, Dict[str, jax.Array]]:
    """The clipped surrogate, value and entropy terms on one minibatch.

    Args:
        params: {"policy": ..., "value": ...}.
        obs: [..., obs] observations as the networks read them (already normalised).
        raw_action: [..., act] the pre-tanh actions taken; old_log_prob: [...] their log pi_old.
        advantages, targets: [...] advantage estimates and value targets.
        hparams: HParams (clip_epsilon, value_cost, entropy_cost are read).
        key: the entropy's resample, with entropy_estimator="resample".
    """
    logits = nets.policy_apply(params["policy"], obs)
    entropy_raw = (networks.sample_raw(key, logits) if nets.entropy_estimator == "resample"
                   else raw_action)
    ratio = jnp.exp(networks.log_prob(logits, raw_action) - old_log_prob)
    if nets.normalize_advantages:
        advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
    clipped = jnp.clip(ratio, 1.0 - hparams.clip_epsilon, 1.0 + hparams.clip_epsilon)
    policy_loss = -jnp.mean(jnp.minimum(ratio * advantages, clipped * advantages))
    squared = (nets.value_apply(params["value"], obs) - targets) ** 2
    if squared.ndim > advantages.ndim:  # several value heads: each head's loss, summed
        squared = squared.sum(-1)
    value_loss = 0.5 * jnp.mean(squared)
    entropy = jnp.mean(networks.entropy(logits, entropy_raw))
    loss = policy_loss + hparams.value_cost * value_loss - hparams.entropy_cost * entropy
    approx_kl = jnp.mean((ratio - 1.0) - jnp.log(ratio))
    return loss, {"train/policy_loss": policy_loss, "train/value_loss": value_loss,
                  "train/entropy": entropy, "train/approx_kl": approx_kl}
