"""The policy of trained parameters, for evaluation, demos and play: its mean action, or
with a key a sample of the tanh-squashed Gaussian that PPO trained."""

from __future__ import annotations

import jax.numpy as jnp

from agpo_jax.nn import networks, normalizer


def make_policy_fn(policy_apply, normalize_observations: bool):
    """make_inference_fn in Brax's sense: (params, obs_stats) -> act, where act(obs) is the
    deterministic action and act(obs, key) a sampled one (the policy the training rollouts
    ran, whose return can differ from the mean action's)."""

    def make(params, obs_stats):
        def act(obs, key=None):
            if normalize_observations:
                obs = normalizer.normalize(obs_stats, obs)
            logits = policy_apply(params, obs)
            if key is None:
                return networks.mode(logits)
            return jnp.tanh(networks.sample_raw(key, logits))
        return act

    return make
