"""Acting in the envs: the training rollout and the deterministic evaluation.

    env_step = make_env_step(train_env, policy_apply, normalize)
    rollout = make_rollout(config, train_env, policy_apply, bonus, normalize)
    env_state, episodes, data, metrics = rollout(params, obs_stats, bonus_state, env_state,
                                                 episodes, key)
    evaluate = make_evaluate(config, eval_env, make_policy, episode_length)

`train_env` is batched (`envs.wrap`), `eval_env` too (`envs.wrap_eval`). A rollout's
`Transition` leaves are [U, T, B]: U unrolls of T steps of B envs.
"""

from __future__ import annotations

from typing import Callable, Dict, NamedTuple

import jax
import jax.numpy as jnp

from agpo_jax.bonuses.base import Bonus
from agpo_jax.config import TrainConfig
from agpo_jax.nn import networks


class Transition(NamedTuple):
    """One env step of a batch; inside a rollout every leaf has leading [U, T, B]."""

    obs: jax.Array         # [B, obs]
    raw_action: jax.Array  # [B, act] pre-tanh sample
    action: jax.Array      # [B, act] env action tanh(raw)
    log_prob: jax.Array    # [B]
    reward: jax.Array      # [B] env reward
    bonus: jax.Array       # [B] unscaled bonus B(s, a, s')
    terminated: jax.Array  # [B]
    done: jax.Array        # [B] terminated or truncated
    next_obs: jax.Array    # [B, obs] true next observation (before auto-reset)
    task_reward: jax.Array  # [B] the reward the task is scored on
    nonfinite: jax.Array   # [B] 1 where the step went non-finite (envs.FiniteGuard)


def make_env_step(train_env, policy_apply: Callable, normalize: Callable):
    """step(params, obs_stats, carry, key) -> (carry, (Transition, (finished, rewarded))).

    carry is (env_state, episode_return, episode_rewarded): the running task return of
    each env's episode and whether its env reward was ever above 0. `finished` and
    `rewarded` are their values at this step, before an ended episode resets them. The
    transition's bonus is zeros: the rollout scores it after the scan, on whole unrolls."""

    def step(params, obs_stats, carry, key):
        env_state, episode_return, episode_rewarded = carry
        logits = policy_apply(params["policy"], normalize(obs_stats, env_state.obs))
        raw_action = networks.sample_raw(key, logits)
        action = jnp.tanh(raw_action)
        next_state = train_env.step(env_state, action)
        task_reward = next_state.metrics["task_reward"]
        transition = Transition(
            obs=env_state.obs, raw_action=raw_action, action=action,
            log_prob=networks.log_prob(logits, raw_action), reward=next_state.reward,
            bonus=jnp.zeros_like(next_state.reward),
            terminated=next_state.done * (1.0 - next_state.info["truncation"]),
            done=next_state.done, next_obs=next_state.info["final_obs"],
            task_reward=task_reward, nonfinite=next_state.info["nonfinite"])
        finished = episode_return + task_reward
        rewarded = jnp.maximum(episode_rewarded, (next_state.reward > 0).astype(jnp.float32))
        ended = next_state.done > 0
        carry = (next_state, jnp.where(ended, 0.0, finished), jnp.where(ended, 0.0, rewarded))
        return carry, (transition, (finished, rewarded))

    return step


def make_rollout(config: TrainConfig, train_env, policy_apply: Callable, bonus: Bonus,
                 normalize: Callable):
    """rollout(params, obs_stats, bonus_state, env_state, episodes, key)
    -> (env_state, episodes, Transition [U, T, B], metrics); episodes as in make_env_step."""
    env_step = make_env_step(train_env, policy_apply, normalize)
    num_envs, unroll = config.ppo.num_envs, config.ppo.unroll_length

    def score(bonus_state, data):
        """B(s, a, s') of a finished rollout, one unroll's T * B transitions at a time: the
        detectors score large batches far faster than one env step's B."""

        def one_unroll(arrays):  # [T, B, ...] each
            obs, action, next_obs = (x.reshape((unroll * num_envs,) + x.shape[2:]) for x in arrays)
            return bonus.compute(bonus_state, obs, action, next_obs).reshape(unroll, num_envs)

        return jax.lax.map(one_unroll, (data.obs, data.action, data.next_obs))

    def rollout(params, obs_stats, bonus_state, env_state, episodes, key):
        def one_unroll(carry, unroll_key):
            step = lambda c, k: env_step(params, obs_stats, c, k)
            return jax.lax.scan(step, carry, jax.random.split(unroll_key, unroll))

        (env_state, *episodes), (data, (finished, rewarded)) = jax.lax.scan(
            one_unroll, (env_state, *episodes), jax.random.split(key, config.unrolls_per_update))
        data = data._replace(bonus=score(bonus_state, data))
        done = data.done > 0
        metrics = {"train/episode_return_sum": jnp.sum(jnp.where(done, finished, 0.0)),
                   "train/rewarded_episodes": jnp.sum(jnp.where(done, rewarded, 0.0)),
                   "train/episodes": done.sum().astype(jnp.float32),
                   "guard/nonfinite_share": data.nonfinite.mean()}
        return env_state, tuple(episodes), data, metrics

    return rollout


def make_evaluate(config: TrainConfig, eval_env, make_policy: Callable, episode_length: int):
    """evaluate(policy_params, obs_stats, key) -> eval metrics: deterministic episodes on
    config.num_eval_envs fresh envs, each counted until its first end."""
    num = config.num_eval_envs

    def evaluate(policy_params, obs_stats, key) -> Dict[str, jax.Array]:
        env_state = eval_env.reset(jax.random.split(key, num))
        policy = make_policy(policy_params, obs_stats)

        def step(carry, _):
            env_state, ret, task_ret, length, alive = carry
            env_state = eval_env.step(env_state, policy(env_state.obs))
            ret = ret + alive * env_state.reward
            task_ret = task_ret + alive * env_state.metrics["task_reward"]
            length = length + alive
            alive = alive * (1.0 - env_state.done)
            return (env_state, ret, task_ret, length, alive), None

        zeros = jnp.zeros(num)
        init = (env_state, zeros, zeros, zeros, jnp.ones(num))
        (_, ret, task_ret, length, _), _ = jax.lax.scan(step, init, None, length=episode_length)
        return {"eval/episode_return": ret.mean(), "eval/episode_return_std": ret.std(),
                "eval/task_return": task_ret.mean(), "eval/task_return_std": task_ret.std(),
                "eval/episode_length": length.mean()}

    return evaluate
