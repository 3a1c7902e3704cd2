"""Generalised advantage estimation that bootstraps on time-outs (Schulman et al. 2016)."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def compute_gae(rewards, values, next_values, terminated, done, discounting, gae_lambda):
    """Advantages and value targets over a [T, B] unroll.

    Args:
        rewards:     [T, B] the reward the update learns from.
        values:      [T, B] V(s_t).
        next_values: [T, B] V(s'_t) on the true next state, before any auto-reset.
        terminated:  [T, B] 1 where s'_t is terminal (no bootstrap).
        done:        [T, B] 1 where the episode ended (terminated or timed out):
                     the recursion does not run across it.
    Returns:
        (advantages [T, B], targets [T, B])

    delta_t = r_t + gamma (1 - terminated_t) V(s'_t) - V(s_t)
    A_t     = delta_t + gamma lambda (1 - done_t) A_{t+1}
    At a time-out, done = 1 but terminated = 0: the step still bootstraps on V(s'_t).
    """
    deltas = rewards + discounting * (1.0 - terminated) * next_values - values

    def backward(advantage, inputs):
        delta, d = inputs
        advantage = delta + discounting * gae_lambda * (1.0 - d) * advantage
        return advantage, advantage

    _, advantages = jax.lax.scan(backward, jnp.zeros_like(deltas[0]), (deltas, done), reverse=True)
    return advantages, advantages + values


def compute_brax_advantages(rewards, values, next_values, terminated, done, discounting,
                            gae_lambda):
    """Brax 0.14's policy advantage, with GAE's lambda-return as the value target.

    Same arguments and returns as `compute_gae`. Brax's `ppo.losses.compute_gae` returns
    the lambda-returns v_t (our targets) and, as the advantage,

        A_t = r_t + gamma (1 - terminated_t) v_{t+1} - V(s_t),

    where v_{t+1} is the lambda-return of the next step. So A_t = delta_t + gamma A^GAE_{t+1}:
    one step past t, the tail is weighted by gamma, not gamma * lambda. Where the episode
    ended at t, or the unroll ends, v_{t+1} is V(s'_t) on the true next state. (Brax itself
    zeroes a timed-out step's advantage, because its auto-reset loses s'_t; we keep it and
    bootstrap, as `compute_gae` does.)
    """
    _, targets = compute_gae(rewards, values, next_values, terminated, done, discounting,
                             gae_lambda)
    following = jnp.concatenate([targets[1:], next_values[-1:]], axis=0)
    following = jnp.where(done > 0, next_values, following)
    advantages = rewards + discounting * (1.0 - terminated) * following - values
    return advantages, targets


ESTIMATORS = {"gae": compute_gae, "brax": compute_brax_advantages}


def two_head_advantages(estimator, rewards, values, next_values, terminated, done, discounts,
                        gae_lambda, scales):
    """RND's two value heads (Burda et al. 2018, Section 2.3): an episodic extrinsic return
    and a non-episodic intrinsic one, each with its own discount, advantages mixed.

    Args:
        rewards, values, next_values: [T, B, 2], head 0 extrinsic, head 1 intrinsic.
        terminated, done: [T, B], for the extrinsic head only: the intrinsic return runs
            on across episode ends (an episode's end is not the end of novelty).
        discounts: (gamma_E, gamma_I); scales: (c_E, c_I).
    Returns:
        (advantages [T, B] = c_E A_E + c_I A_I, targets [T, B, 2])
    """
    extrinsic = estimator(rewards[..., 0], values[..., 0], next_values[..., 0], terminated, done,
                          discounts[0], gae_lambda)
    never = jnp.zeros_like(done)
    intrinsic = estimator(rewards[..., 1], values[..., 1], next_values[..., 1], never, never,
                          discounts[1], gae_lambda)
    advantages = scales[0] * extrinsic[0] + scales[1] * intrinsic[0]
    return advantages, jnp.stack([extrinsic[1], intrinsic[1]], axis=-1)
