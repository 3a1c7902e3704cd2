"""POfD's bonus (Kang et al. 2018; Eq. (5) of the AGPO paper): a GAIL-style discriminator.

D(s, a) is the probability that a pair comes from the policy rather than the
demonstrations. It is trained after every rollout on balanced minibatches of policy and demo
pairs (binary cross-entropy), by default one Adam step per PPO minibatch step
(`TrainConfig.auxiliary_steps`), and
the bonus is -log D(s, a) = softplus(-logit): large where the policy's pairs
look like the demos'. The trainer scales it by lambda (= `bonus_scale`).
Inputs are standardised with the demo pairs' statistics.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct

from agpo_jax.bonuses.base import Bonus, flatten
from agpo_jax.nn.networks import make_mlp

MAX_BONUS = 10.0  # -log D is clipped at D = e^-10 so that one pair can't dominate


@struct.dataclass
class POfDState:
    params: Any
    opt_state: Any


def make_pofd_bonus(config, demo_pairs: np.ndarray) -> Bonus:
    demo_pairs = jnp.asarray(demo_pairs, jnp.float32)
    mean, std = demo_pairs.mean(0), demo_pairs.std(0)
    std = jnp.where(std > 1e-6, std, 1.0)
    net = make_mlp(demo_pairs.shape[1], config.pofd.disc_hidden, 1)
    optimizer = optax.adam(config.pofd.disc_learning_rate)
    steps, rows = config.auxiliary_steps[:2]

    def logit(params, pairs):
        """log-odds that pairs [..., obs + act] come from the policy."""
        return net.apply(params, (pairs - mean) / std)[..., 0]

    def init(key):
        params = net.init(key)
        return POfDState(params, optimizer.init(params))

    def compute(state, obs, action, next_obs):
        z = logit(state.params, jnp.concatenate([obs, action], axis=-1))
        return jnp.minimum(jax.nn.softplus(-z), MAX_BONUS)  # -log D(s, a)

    def loss(params, policy_pairs, demo_batch):
        # Policy pairs are labelled 1, demo pairs 0.
        policy_term = optax.sigmoid_binary_cross_entropy(logit(params, policy_pairs), 1.0)
        demo_term = optax.sigmoid_binary_cross_entropy(logit(params, demo_batch), 0.0)
        return policy_term.mean() + demo_term.mean()

    def accuracy(params, policy_pairs, demo_batch):
        return 0.5 * ((logit(params, policy_pairs) > 0).mean() + (logit(params, demo_batch) < 0).mean())

    def update(key, state, batch, update_index, hparams):
        flat = flatten(batch)
        pairs = jnp.concatenate([flat.obs, flat.action], axis=-1)
        key_policy, key_demo = jax.random.split(key)
        policy_idx = jax.random.randint(key_policy, (steps, rows), 0, pairs.shape[0])
        demo_idx = jax.random.randint(key_demo, (steps, rows), 0, demo_pairs.shape[0])

        def step(carry, idx):
            params, opt_state = carry
            value, grads = jax.value_and_grad(loss)(params, pairs[idx[0]], demo_pairs[idx[1]])
            updates, opt_state = optimizer.update(grads, opt_state, params)
            return (optax.apply_updates(params, updates), opt_state), value

        (params, opt_state), losses = jax.lax.scan(step, (state.params, state.opt_state),
                                                   (policy_idx, demo_idx))
        metrics = {"pofd/disc_loss": losses.mean(),
                   "pofd/disc_accuracy": accuracy(params, pairs[policy_idx[-1]],
                                                  demo_pairs[demo_idx[-1]])}
        return POfDState(params, opt_state), metrics

    return Bonus(init=init, warmup=lambda key, state, batch: state, compute=compute,
                 update=update)
