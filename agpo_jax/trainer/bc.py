"""Behaviour-cloning pre-training of the policy (ppo_bc; Section 5.1 of the paper).

The policy's deterministic action tanh(mu(s)) is regressed on the demo actions
with an L2 loss, for `bc_epochs` epochs of Adam at `bc_learning_rate` (the
paper: 40 epochs, lr 3e-4). The observation normaliser is first set to the
demos' statistics and BC trains on normalised observations, so PPO continues
from the same normaliser (its running statistics keep updating from there).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import optax

from agpo_jax.nn import networks, normalizer


def bc_loss(policy_apply, params, obs_stats, obs, actions, normalize: bool = True):
    """Mean squared error between tanh(mu(s)) and the demo actions."""
    x = normalizer.normalize(obs_stats, obs) if normalize else obs
    return jnp.mean(jnp.sum((networks.mode(policy_apply(params, x)) - actions) ** 2, axis=-1))


def make_bc_init(config, policy_apply, demo_obs: np.ndarray, demo_actions: np.ndarray):
    """policy_init(key, policy_params, obs_stats) -> (policy_params, obs_stats) for make_train."""
    demo_obs = jnp.asarray(demo_obs, jnp.float32)
    demo_actions = jnp.asarray(demo_actions, jnp.float32)
    n = demo_obs.shape[0]
    batch = min(config.bc.bc_batch, n)
    steps_per_epoch = max(1, n // batch)
    optimizer = optax.adam(config.bc.bc_learning_rate)
    normalize = config.ppo.normalize_observations

    def policy_init(key, params, obs_stats):
        if normalize:
            obs_stats = normalizer.from_data(demo_obs)
        opt_state = optimizer.init(params)

        def epoch(carry, key_epoch):
            order = jax.random.permutation(key_epoch, n)[: steps_per_epoch * batch]
            return jax.lax.scan(step, carry, order.reshape(steps_per_epoch, batch))

        def step(carry, rows):
            params, opt_state = carry
            loss, grads = jax.value_and_grad(
                lambda p: bc_loss(policy_apply, p, obs_stats, demo_obs[rows], demo_actions[rows],
                                  normalize))(params)
            updates, opt_state = optimizer.update(grads, opt_state, params)
            return (optax.apply_updates(params, updates), opt_state), loss

        (params, _), _ = jax.lax.scan(epoch, (params, opt_state),
                                      jax.random.split(key, config.bc.bc_epochs))
        return params, obs_stats

    return policy_init
