"""PPO as one pure, jittable program: rollout, bonus, GAE, epochs x minibatches, evaluation.

    trainer = make_train(config, env, bonus)
    state, metrics = jax.jit(trainer.train)(key, config.hparams())
    # a seed sweep in one program:
    state, metrics = jax.jit(jax.vmap(trainer.train, in_axes=(0, None)))(keys, config.hparams())

`trainer.step(state, hparams, batch)` runs `batch` chunks of `config.updates_per_eval`
updates and evaluates the policy each chunk ended with, all `batch` evaluations in one
vmapped call: the numbers of `batch` sequential evaluations in fewer sequential env
steps. agpo_jax/loop.py drives `step` from the host (progress, rows, checkpoints, time
budgets); `train` is `init`, then `config.num_evals` chunks, `config.eval_batch` a step.

The layers: trainer/rollout.py acts (rollout, evaluation), trainer/learn.py updates
(learning reward, advantages, minibatch steps), trainer/losses.py is the loss, and
this module wires them to a bonus and the non-finite guard.
"""

from __future__ import annotations

from typing import Any, Callable, Dict, NamedTuple, Optional

import jax
import jax.numpy as jnp
import optax
from flax import struct

from agpo_jax.bonuses.base import Bonus, BonusBatch, where_rewarded, zero_bonus
from agpo_jax.config import HParams, TrainConfig
from agpo_jax.envs import Env, wrap, wrap_eval
from agpo_jax.nn import make_policy_fn, networks, normalizer
from agpo_jax.trainer import guard, losses
from agpo_jax.trainer.learn import make_learn
from agpo_jax.trainer.rollout import make_env_step, make_evaluate, make_rollout


@struct.dataclass
class TrainState:
    """Everything that changes during training; checkpointed whole."""

    params: Dict[str, Any]          # {"policy": ..., "value": ...}
    opt_state: Any
    obs_stats: normalizer.RunningStats
    env_state: Any
    bonus_state: Any
    key: jax.Array
    update_step: jax.Array          # []
    env_steps: jax.Array            # [] int32
    episode_return: jax.Array       # [B] running task return of each env
    episode_rewarded: jax.Array     # [B] 1 once the env's episode got an env reward > 0


class EvalSnapshot(NamedTuple):
    """What one evaluation needs: the policy and normaliser it scores, and its key."""

    policy_params: Any
    obs_stats: normalizer.RunningStats
    key: jax.Array


class Trainer(NamedTuple):
    init: Callable[[jax.Array, HParams], TrainState]
    # step(state, hparams, batch=1) -> (state, metrics, snapshots), leaves [batch, ...];
    # `batch` is static. The snapshots are the policies the evaluations scored.
    step: Callable[..., tuple]
    # train(key, hparams) -> (final state, metrics [num_evals, ...]).
    train: Callable[[jax.Array, HParams], tuple]
    evaluate: Callable[[EvalSnapshot], Dict[str, jax.Array]]
    # policy(policy_params, obs_stats) -> obs -> deterministic action.
    policy: Callable[[Any, normalizer.RunningStats], Callable]


def episode_length(config: TrainConfig, env: Env) -> int:
    """The training envs' time limit and the evaluation's length."""
    return config.episode_length or env.episode_length


class Parts(NamedTuple):
    """The trainer's building blocks, for make_train and for profiling them apart."""

    policy_net: networks.Network
    value_net: networks.Network
    optimizer: optax.GradientTransformation
    train_env: Any
    normalize: Callable
    make_policy: Callable
    rollout: Callable   # trainer.rollout.make_rollout
    learn: Callable     # trainer.learn.make_learn
    evaluate: Callable  # trainer.rollout.make_evaluate


def make_parts(config: TrainConfig, env: Env, bonus: Bonus) -> Parts:
    length = episode_length(config, env)
    train_env, eval_env = wrap(env, length), wrap_eval(env, length)
    obs_size, action_size = env.observation_size, env.action_size
    policy_net = networks.make_policy_network(obs_size, action_size, config.ppo.policy_hidden,
                                             config.ppo.policy_init_scale)
    heads = 2 if config.intrinsic_value_head else 1
    value_net = networks.make_value_network(obs_size, config.ppo.value_hidden, heads)
    adam = optax.scale_by_adam(eps=config.ppo.adam_eps)
    optimizer = (optax.chain(optax.clip_by_global_norm(config.ppo.max_grad_norm), adam)
                 if config.ppo.max_grad_norm > 0 else adam)

    def normalize(stats, obs):
        return normalizer.normalize(stats, obs) if config.ppo.normalize_observations else obs

    make_policy = make_policy_fn(policy_net.apply, config.ppo.normalize_observations)
    nets = losses.LossNetworks(policy_net.apply, value_net.apply, config.ppo.entropy_estimator,
                               config.ppo.normalize_advantages)
    return Parts(policy_net, value_net, optimizer, train_env, normalize, make_policy,
                 rollout=make_rollout(config, train_env, policy_net.apply, bonus, normalize),
                 learn=make_learn(config, nets, optimizer, normalize),
                 evaluate=make_evaluate(config, eval_env, make_policy, length))


def _share(total: jax.Array, count: jax.Array) -> jax.Array:
    return jnp.where(count > 0, total / jnp.maximum(count, 1.0), jnp.nan)


def chunk_metrics(metrics: Dict[str, jax.Array]) -> Dict[str, jax.Array]:
    """A chunk's metrics from its updates' (leaves [updates_per_eval]): means, except the
    episode counts, which are summed into the chunk's episode return and rewarded share
    (NaN where no episode ended in the chunk), and the sums where the env reward was and was
    not above 0 (bonuses.base.where_rewarded), summed into a mean on each (NaN where there
    were none)."""
    episodes = metrics["train/episodes"].sum()
    returns = metrics.pop("train/episode_return_sum").sum()
    rewarded = metrics.pop("train/rewarded_episodes").sum()
    prefixes = [k[:-len("/rewarded_sum")] for k in metrics if k.endswith("/rewarded_sum")]
    split = {p: {k: metrics.pop(f"{p}/{k}").sum() for k in
                 ("rewarded_sum", "rewarded_steps", "unrewarded_sum", "unrewarded_steps")}
             for p in prefixes}
    metrics = {k: v.mean() for k, v in metrics.items()}
    for p, sums in split.items():
        metrics[f"{p}/on_rewarded_steps"] = _share(sums["rewarded_sum"], sums["rewarded_steps"])
        metrics[f"{p}/off_rewarded_steps"] = _share(sums["unrewarded_sum"], sums["unrewarded_steps"])
    metrics["train/episodes"] = episodes
    metrics["train/episode_return"] = _share(returns, episodes)
    # On a sparse task: whether exploration finds the reward at all.
    metrics["train/rewarded_episode_share"] = _share(rewarded, episodes)
    return metrics


def annealed(config: TrainConfig, hparams: HParams, update_step: jax.Array) -> HParams:
    """hparams with the step size of update `update_step` (0-based) of the run: unchanged,
    or with anneal_learning_rate scaled by 1 - update_step / num_updates."""
    if not config.ppo.anneal_learning_rate:
        return hparams
    remaining = 1.0 - update_step.astype(jnp.float32) / config.num_updates
    return hparams.replace(learning_rate=hparams.learning_rate * remaining)


def make_update(config: TrainConfig, parts: Parts, bonus: Bonus) -> Callable:
    """(state, hparams) -> (state, metrics): one update, Algorithm 1's loop body."""

    def update(state: TrainState, hparams: HParams):
        """Rollout, bonus update, normaliser update, then PPO's epochs x minibatches."""
        key, key_rollout, key_bonus, key_epochs = jax.random.split(state.key, 4)
        env_state, (episode_return, episode_rewarded), data, rollout_metrics = parts.rollout(
            state.params, state.obs_stats, state.bonus_state, state.env_state,
            (state.episode_return, state.episode_rewarded), key_rollout)
        bonus_state, bonus_metrics = bonus.update(
            key_bonus, state.bonus_state, BonusBatch(data.obs, data.action, data.next_obs,
                                                     data.done, data.reward),
            state.update_step, hparams)
        obs_stats = (normalizer.update(state.obs_stats, data.obs)
                     if config.ppo.normalize_observations else state.obs_stats)
        params, opt_state, metrics = parts.learn(state.params, state.opt_state, obs_stats, data,
                                                 annealed(config, hparams, state.update_step),
                                                 key_epochs)
        metrics.update(rollout_metrics)
        metrics.update(bonus_metrics)
        metrics.update({"bonus/mean": data.bonus.mean(), "bonus/std": data.bonus.std(),
                        "train/env_reward": data.reward.mean(),
                        **where_rewarded("bonus", data.bonus, data.reward)})
        state = state.replace(params=params, opt_state=opt_state, obs_stats=obs_stats,
                              env_state=env_state, bonus_state=bonus_state, key=key,
                              update_step=state.update_step + 1,
                              env_steps=state.env_steps + config.steps_per_update,
                              episode_return=episode_return, episode_rewarded=episode_rewarded)
        return state, metrics

    return update


def make_init(config: TrainConfig, env: Env, parts: Parts, bonus: Bonus,
              policy_init: Optional[Callable]) -> Callable:
    """(key, hparams) -> the first TrainState: networks, optional behaviour cloning, envs,
    and the bonus fitted on one unroll of the initial policy."""
    num_envs, unroll = config.ppo.num_envs, config.ppo.unroll_length

    def init(key: jax.Array, hparams: HParams) -> TrainState:
        key, key_policy, key_value, key_env, key_bonus, key_warmup, key_bc = jax.random.split(key, 7)
        params = {"policy": parts.policy_net.init(key_policy),
                  "value": parts.value_net.init(key_value)}
        obs_stats = normalizer.init(env.observation_size)
        if policy_init is not None:
            params["policy"], obs_stats = policy_init(key_bc, params["policy"], obs_stats)
        env_state = parts.train_env.reset(jax.random.split(key_env, num_envs))
        # Algorithm 1, lines 5-6: one unroll of the initial policy seeds the bonus.
        key_warmup, key_steps = jax.random.split(key_warmup)
        env_step = make_env_step(parts.train_env, parts.policy_net.apply, parts.normalize)
        (env_state, episode_return, episode_rewarded), (data, _) = jax.lax.scan(
            lambda c, k: env_step(params, obs_stats, c, k),
            (env_state, jnp.zeros(num_envs), jnp.zeros(num_envs)),
            jax.random.split(key_steps, unroll))
        bonus_state = bonus.warmup(key_warmup, bonus.init(key_bonus),
                                   BonusBatch(data.obs, data.action, data.next_obs, data.done))
        return TrainState(params=params, opt_state=parts.optimizer.init(params),
                          obs_stats=obs_stats, env_state=env_state, bonus_state=bonus_state,
                          key=key, update_step=jnp.zeros((), jnp.int32),
                          env_steps=jnp.asarray(num_envs * unroll, jnp.int32),
                          episode_return=episode_return, episode_rewarded=episode_rewarded)

    return init


def make_advance(config: TrainConfig, update: Callable) -> Callable:
    """(state, hparams) -> (state, (metrics, snapshot)): one chunk of updates under the
    non-finite guard, and the policy the chunk ended with."""

    def guarded_update(carry, hparams):
        """One update, unless this or an earlier one of the chunk went non-finite: from
        then on the state stays the last finite one, and the fault is reported."""
        state, fault = carry
        new_state, metrics = update(state, hparams)
        fault = guard.first_fault(fault, guard.check(metrics, new_state.params,
                                                     new_state.obs_stats), state.update_step)
        state = jax.tree.map(lambda old, new: jnp.where(fault.code > 0, old, new), state, new_state)
        return (state, fault), metrics

    def advance(state: TrainState, hparams: HParams):
        """One chunk's updates. metrics["guard/fault"] is 0, or the code of the first
        non-finite quantity (trainer.guard.FAULTS), and "guard/fault_update" its update;
        the state returned is then the one before that update."""
        (state, fault), metrics = jax.lax.scan(
            lambda c, _: guarded_update(c, hparams), (state, guard.no_fault()), None,
            length=config.updates_per_eval)
        metrics = chunk_metrics(metrics)
        metrics["env_steps"] = state.env_steps
        metrics["guard/fault"], metrics["guard/fault_update"] = fault.code, fault.update
        key, key_eval = jax.random.split(state.key)
        snapshot = EvalSnapshot(state.params["policy"], state.obs_stats, key_eval)
        return state.replace(key=key), (metrics, snapshot)

    return advance


def make_train(config: TrainConfig, env: Env, bonus: Optional[Bonus] = None,
               policy_init: Optional[Callable] = None) -> Trainer:
    """Builds the trainer.

    Args:
        config: static settings (shapes, counts); coefficients come in as HParams.
        env: an unbatched agpo_jax Env (see `agpo_jax.envs`).
        bonus: a Bonus; None for none.
        policy_init: optional (key, policy_params, obs_stats) -> (policy_params, obs_stats),
            run once at init (behaviour cloning for ppo_bc).
    """
    bonus = bonus or zero_bonus()
    parts = make_parts(config, env, bonus)
    init = make_init(config, env, parts, bonus, policy_init)
    advance = make_advance(config, make_update(config, parts, bonus))

    def evaluate(snapshot: EvalSnapshot) -> Dict[str, jax.Array]:
        return parts.evaluate(snapshot.policy_params, snapshot.obs_stats, snapshot.key)

    def step(state: TrainState, hparams: HParams, batch: int = 1):
        state, (metrics, snapshots) = jax.lax.scan(lambda s, _: advance(s, hparams), state,
                                                   None, length=batch)
        metrics.update(jax.vmap(evaluate)(snapshots))
        return state, metrics, snapshots

    def train(key: jax.Array, hparams: HParams):
        batch = config.eval_batch
        state, metrics = jax.lax.scan(lambda s, _: step(s, hparams, batch)[:2],
                                      init(key, hparams), None, length=config.num_evals // batch)
        return state, jax.tree.map(lambda x: x.reshape((config.num_evals,) + x.shape[2:]), metrics)

    return Trainer(init=init, step=step, train=train, evaluate=evaluate,
                   policy=parts.make_policy)


def pieces(config: TrainConfig, env: Env, bonus: Optional[Bonus] = None) -> Dict[str, Callable]:
    """One update's parts as functions of a TrainState, to time or test them apart:
    rollout(state) -> data; bonus_update(state, data, hparams); learn(state, data,
    hparams); evaluate(state); and policy_apply(policy_params, obs) -> logits, the
    network's raw output. The trainer composes the same functions."""
    bonus = bonus or zero_bonus()
    parts = make_parts(config, env, bonus)

    def rollout(state):
        return parts.rollout(state.params, state.obs_stats, state.bonus_state, state.env_state,
                             (state.episode_return, state.episode_rewarded), state.key)[2]

    def bonus_update(state, data, hparams):
        batch = BonusBatch(data.obs, data.action, data.next_obs, data.done, data.reward)
        return bonus.update(state.key, state.bonus_state, batch, state.update_step, hparams)

    def learn(state, data, hparams):
        return parts.learn(state.params, state.opt_state, state.obs_stats, data, hparams,
                           state.key)

    def evaluate(state):
        return parts.evaluate(state.params["policy"], state.obs_stats, state.key)

    return {"rollout": rollout, "bonus_update": bonus_update, "learn": learn,
            "evaluate": evaluate, "policy_apply": parts.policy_net.apply}
