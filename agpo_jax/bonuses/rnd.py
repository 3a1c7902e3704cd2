"""Random Network Distillation (Burda et al. 2018) as a bonus.

A fixed random target net f and a trained predictor g both read the next
observation, normalised by running statistics and clipped to [-5, 5]. The raw
intrinsic reward is |g(s') - f(s')|^2 (mean over the embedding). It is divided
by a running standard deviation of its discounted return, kept per env as in
the paper. The running std is updated after each rollout, so a rollout's
bonuses use the std of the rollouts before it. The predictor is trained after
each rollout, by default one Adam step per PPO minibatch step on a quarter of a
minibatch's worth of next states (`TrainConfig.auxiliary_steps`), as the RND
paper trains it on a share of every minibatch.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import optax
from flax import struct

from agpo_jax.bonuses.base import Bonus, flatten
from agpo_jax.nn import normalizer
from agpo_jax.nn.networks import make_mlp


@struct.dataclass
class RNDState:
    target: Any
    predictor: Any
    opt_state: Any
    obs_stats: normalizer.RunningStats
    return_stats: normalizer.RunningStats  # of the discounted intrinsic return, [1]
    discounted: jax.Array                  # [num_envs] running discounted intrinsic return


def make_rnd_bonus(config, obs_size: int, num_envs: int) -> Bonus:
    target_net = make_mlp(obs_size, config.rnd.rnd_hidden, config.rnd.rnd_embedding)
    predictor_net = make_mlp(obs_size, config.rnd.rnd_hidden, config.rnd.rnd_embedding)
    optimizer = optax.adam(config.rnd.rnd_learning_rate)
    steps, rows = config.auxiliary_steps[2:]

    def _inputs(state, next_obs):
        return jnp.clip(normalizer.normalize(state.obs_stats, next_obs), -5.0, 5.0)

    def raw_bonus(state, predictor, next_obs):
        x = _inputs(state, next_obs)
        error = predictor_net.apply(predictor, x) - target_net.apply(state.target, x)
        return jnp.mean(error**2, axis=-1)

    def init(key):
        key_target, key_predictor = jax.random.split(key)
        predictor = predictor_net.init(key_predictor)
        return RNDState(target=target_net.init(key_target), predictor=predictor,
                        opt_state=optimizer.init(predictor), obs_stats=normalizer.init(obs_size),
                        return_stats=normalizer.init(1), discounted=jnp.zeros(num_envs))

    def warmup(key, state, batch):
        # Burda et al. initialise the observation normaliser with the initial policy's states.
        return state.replace(obs_stats=normalizer.from_data(batch.next_obs))

    def compute(state, obs, action, next_obs):
        return raw_bonus(state, state.predictor, next_obs) / jnp.sqrt(state.return_stats.var[0] + 1e-8)

    def update(key, state, batch, update_index, hparams):
        # The running std of the intrinsic return, by the discount of the head that learns it.
        gamma = hparams.intrinsic_discounting if config.rnd.rnd_value_head else hparams.discounting
        # batch leaves are [U, T, B, ...]: walk the U * T steps in time order, per env.
        next_obs = batch.next_obs.reshape((-1,) + batch.next_obs.shape[2:])  # [U*T, B, obs]
        raw = raw_bonus(state, state.predictor, next_obs)                     # [U*T, B]

        def forward_filter(running, r):
            running = gamma * running + r
            return running, running

        discounted, returns = jax.lax.scan(forward_filter, state.discounted, raw)
        return_stats = normalizer.update(state.return_stats, returns.reshape(-1, 1))
        obs_stats = normalizer.update(state.obs_stats, next_obs)
        flat_next = flatten(batch).next_obs
        idx = jax.random.randint(key, (steps, rows), 0, flat_next.shape[0])

        def step(carry, rows):
            predictor, opt_state = carry
            loss, grads = jax.value_and_grad(
                lambda p: raw_bonus(state, p, flat_next[rows]).mean())(predictor)
            updates, opt_state = optimizer.update(grads, opt_state, predictor)
            return (optax.apply_updates(predictor, updates), opt_state), loss

        (predictor, opt_state), losses = jax.lax.scan(step, (state.predictor, state.opt_state), idx)
        state = state.replace(predictor=predictor, opt_state=opt_state, obs_stats=obs_stats,
                              return_stats=return_stats, discounted=discounted)
        return state, {"rnd/predictor_loss": losses.mean(), "rnd/raw_bonus": raw.mean()}

    return Bonus(init=init, warmup=warmup, compute=compute, update=update)
