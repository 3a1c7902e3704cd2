"""The deterministic policy of trained parameters, for evaluation, demos and play."""

from __future__ import annotations

from agpo_jax.nn import networks, normalizer


def make_policy_fn(policy_apply, normalize_observations: bool):
    """make_inference_fn in Brax's sense: (params, obs_stats) -> obs -> deterministic action."""

    def make(params, obs_stats):
        def act(obs):
            if normalize_observations:
                obs = normalizer.normalize(obs_stats, obs)
            return networks.mode(policy_apply(params, obs))
        return act

    return make
