"""PPO's update on a finished rollout: the learning reward, advantages, then epochs of
minibatch steps.

    learn = make_learn(config, nets, optimizer, normalize)
    params, opt_state, metrics = learn(params, opt_state, obs_stats, data, hparams, key)

`data` is a rollout's `Transition` with leaves [U, T, B]; the update batches it as U * B
sequences of T steps, as Brax does.
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp
import optax

from agpo_jax.config import TrainConfig
from agpo_jax.trainer import losses
from agpo_jax.trainer.gae import ESTIMATORS, two_head_advantages


def learning_reward(data, hparams, two_heads: bool) -> jax.Array:
    """T = R + beta * B, scaled: the reward the update learns from (the paper's Eq. 6).
    With RND's two heads, [..., 2]: the scaled env reward, and the bonus for the
    intrinsic head."""
    if two_heads:
        return jnp.stack([hparams.reward_scaling * data.reward, data.bonus], axis=-1)
    return hparams.reward_scaling * (data.reward + hparams.bonus_scale * data.bonus)


def estimate(estimator: Callable, two_heads: bool, rewards, values, next_values, terminated,
             done, hparams):
    """Advantages and value targets of one [T, B] unroll (or of [T, b] sequences)."""
    if two_heads:
        return two_head_advantages(
            estimator, rewards, values, next_values, terminated, done,
            (hparams.discounting, hparams.intrinsic_discounting), hparams.gae_lambda,
            (hparams.extrinsic_scale, hparams.bonus_scale))
    return estimator(rewards, values, next_values, terminated, done, hparams.discounting,
                     hparams.gae_lambda)


def global_norm(tree) -> jax.Array:
    """The global L2 norm of a pytree (what optax.clip_by_global_norm clips)."""
    return jnp.sqrt(sum(jnp.sum(jnp.square(x)) for x in jax.tree.leaves(tree)))


def make_advantages(config: TrainConfig, value_apply: Callable, normalize: Callable):
    """(advantages, sequence_advantages, batch_values) for the config's estimator.

    advantages(params, obs_stats, data, hparams): of a rollout, leaves [U, T, B].
    sequence_advantages(params, obs_stats, data, final_values, hparams): of [T, b]
        sequences with the current value net, as Brax's loss has them.
    batch_values(params, obs_stats, obs [U, T, B, obs]): V, one unroll at a time."""
    estimator = ESTIMATORS[config.ppo.advantage_estimator]
    two_heads = config.intrinsic_value_head

    def batch_values(params, obs_stats, obs):
        # One unroll at a time: the hidden activations of the whole batch at once would
        # take gigabytes (cartpole's preset: 5 seeds x 983,040 steps x 256 wide).
        return jax.lax.map(lambda o: value_apply(params["value"], normalize(obs_stats, o)), obs)

    def advantages(params, obs_stats, data, hparams):
        values = batch_values(params, obs_stats, data.obs)
        next_values = batch_values(params, obs_stats, data.next_obs)
        rewards = learning_reward(data, hparams, two_heads)
        over_unrolls = jax.vmap(lambda *unroll: estimate(estimator, two_heads, *unroll, hparams))
        return over_unrolls(rewards, values, next_values, data.terminated, data.done)

    def sequence_advantages(params, obs_stats, data, final_values, hparams):
        """Inside a sequence, s'_t is s_{t+1} unless the episode ended at t, so V(s'_t)
        reuses V(s_{t+1}), which the loss computes anyway (XLA shares the two), and only
        the last step's V(s'_{T-1}) is new. Where an episode ended inside the sequence,
        V(s'_t) is `final_values`, computed once per batch before the epochs: it
        bootstraps time-outs only (a terminal step's is multiplied by 0), where Brax's own
        loss zeroes the step."""
        values = value_apply(params["value"], normalize(obs_stats, data.obs))
        last = value_apply(params["value"], normalize(obs_stats, data.next_obs[-1]))
        following = jnp.concatenate([values[1:], last[None]], axis=0)
        ended_inside = (data.done > 0).at[-1].set(False)
        if two_heads:
            ended_inside = ended_inside[..., None]
        next_values = jnp.where(ended_inside, final_values, following)
        rewards = learning_reward(data, hparams, two_heads)
        return estimate(estimator, two_heads, rewards, values, next_values, data.terminated,
                        data.done, hparams)

    return advantages, sequence_advantages, batch_values


def make_learn(config: TrainConfig, nets: losses.LossNetworks, optimizer, normalize: Callable):
    """learn(params, opt_state, obs_stats, data, hparams, key) -> (params, opt_state,
    the loss metrics averaged over the update): advantages (here, or per minibatch with
    gae_per_minibatch), then update_epochs x num_minibatches steps."""
    advantages, sequence_advantages, batch_values = make_advantages(
        config, nets.value_apply, normalize)
    num_minibatches, batch_size = config.ppo.num_minibatches, config.ppo.batch_size

    def loss(params, obs_stats, batch, adv, targets, hparams, key):
        return losses.ppo_loss(params, nets, normalize(obs_stats, batch.obs), batch.raw_action,
                               batch.log_prob, adv, targets, hparams, key)

    def minibatch_step(carry, inputs, obs_stats, hparams):
        params, opt_state = carry
        minibatch, key = inputs
        if config.ppo.gae_per_minibatch:  # Brax's way: the minibatch's sequences, current values
            batch, final_values = minibatch
            time_major = lambda x: jnp.swapaxes(x, 0, 1)  # [batch, T] <-> [T, batch]
            adv, targets = jax.tree.map(time_major, jax.lax.stop_gradient(sequence_advantages(
                params, obs_stats, jax.tree.map(time_major, batch), time_major(final_values),
                hparams)))
        else:
            batch, adv, targets = minibatch
        grads, metrics = jax.grad(loss, has_aux=True)(params, obs_stats, batch, adv, targets,
                                                       hparams, key)
        metrics["train/grad_norm_policy"] = global_norm(grads["policy"])
        metrics["train/grad_norm_value"] = global_norm(grads["value"])
        updates, opt_state = optimizer.update(grads, opt_state, params)
        updates = jax.tree.map(lambda u: -hparams.learning_rate * u, updates)
        return (optax.apply_updates(params, updates), opt_state), metrics

    def epoch(carry, key, sequences, obs_stats, hparams):
        """One pass over the batch in num_minibatches shuffled minibatches of sequences."""
        order = jax.random.permutation(key, batch_size * num_minibatches)
        shuffled = jax.tree.map(
            lambda x: x[order].reshape((num_minibatches, batch_size) + x.shape[1:]), sequences)
        # The minibatches' own keys (the entropy's resample) leave the permutation's key as it was.
        keys = jax.random.split(jax.random.fold_in(key, 1), num_minibatches)
        step = lambda c, inputs: minibatch_step(c, inputs, obs_stats, hparams)
        return jax.lax.scan(step, carry, (shuffled, keys))

    def learn(params, opt_state, obs_stats, data, hparams, key):
        unroll = config.ppo.unroll_length
        # [U, T, B, ...] -> sequences [U * B, T, ...], as Brax batches them.
        to_sequences = lambda x: jnp.swapaxes(x, 1, 2).reshape((-1, unroll) + x.shape[3:])
        if config.ppo.gae_per_minibatch:
            final_values = batch_values(params, obs_stats, data.next_obs)
            sequences = jax.tree.map(to_sequences, (data, final_values))
        else:
            adv, targets = advantages(params, obs_stats, data, hparams)
            sequences = jax.tree.map(to_sequences, (data, adv, targets))
        one_epoch = lambda c, k: epoch(c, k, sequences, obs_stats, hparams)
        (params, opt_state), loss_metrics = jax.lax.scan(
            one_epoch, (params, opt_state), jax.random.split(key, config.ppo.update_epochs))
        return params, opt_state, {k: v.mean() for k, v in loss_metrics.items()}

    return learn
