"""PPO as one pure, jittable program: rollout, GAE, epochs x minibatches, evaluation.

    trainer = make_train(config, env, bonus)
    state, metrics = jax.jit(trainer.train)(key, config.hparams())
    # a seed sweep in one program:
    state, metrics = jax.jit(jax.vmap(trainer.train, in_axes=(0, None)))(keys, config.hparams())

`trainer.chunk(state, hparams)` runs `config.updates_per_eval` updates and one
evaluation. `chunk` is `advance` (the updates, and an `EvalSnapshot` of what
the evaluation needs) followed by `evaluate(snapshot)`. A caller may keep the
snapshots and evaluate several in one batch later, which gives the same numbers in
fewer sequential env steps. `chunks(state, hparams, batch)` does so for `batch` chunks;
`train` (`init`, then `config.num_evals` chunks) runs `chunks` of `config.eval_batch`.
Every entry point drives `chunks` from agpo_jax/loop.py's host loop (progress, rows,
checkpoints, time budgets).

One loop level per function: `_env_step` (one step of B envs), `_rollout`
(U unrolls of T steps), `_update_minibatch`, `_update_epoch`, `_update_step`.
"""

from __future__ import annotations

from typing import Any, Callable, Dict, NamedTuple, Optional

import jax
import jax.numpy as jnp
import optax
from flax import struct

from agpo_jax.bonuses.base import Bonus, BonusBatch, zero_bonus
from agpo_jax.config import HParams, TrainConfig
from agpo_jax.envs import Env, wrap, wrap_eval
from agpo_jax.nn import make_policy_fn, networks, normalizer
from agpo_jax.trainer import guard, losses
from agpo_jax.trainer.gae import ESTIMATORS, two_head_advantages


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
    chunk: Callable[[TrainState, HParams], tuple]
    # chunk(state, hparams) == evaluate(snapshot) merged into advance's metrics, where
    # (state, metrics, snapshot) = advance(state, hparams).
    advance: Callable[[TrainState, HParams], tuple]
    evaluate: Callable[[EvalSnapshot], Dict[str, jax.Array]]
    # chunks(state, hparams, batch): `batch` chunks, their evals in one batch (batch static).
    chunks: Callable[[TrainState, HParams, int], tuple]
    train: Callable[[jax.Array, HParams], tuple]
    policy_apply: Callable[[Any, jax.Array], jax.Array]
    config: TrainConfig
    episode_length: int             # the eval's (and the training envs' time limit)
    # The compiled pieces of one update, apart, for profiling (experiments/bench_train.py):
    # rollout(state) -> data; bonus_update(state, data); learn(state, data, hparams);
    # evaluate(state). `chunk` composes the same functions.
    pieces: Dict[str, Callable]


def _norm(tree) -> jax.Array:
    """The global L2 norm of a pytree (what optax.clip_by_global_norm clips)."""
    return jnp.sqrt(sum(jnp.sum(jnp.square(x)) for x in jax.tree.leaves(tree)))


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
    episode_length = config.episode_length or env.episode_length
    train_env = wrap(env, episode_length)
    eval_env = wrap_eval(env, episode_length)
    obs_size, action_size = env.observation_size, env.action_size
    policy_net = networks.make_policy_network(obs_size, action_size, config.policy_hidden,
                                             config.policy_init_scale)
    two_heads = config.intrinsic_value_head
    value_net = networks.make_value_network(obs_size, config.value_hidden, 2 if two_heads else 1)
    adam = optax.scale_by_adam(eps=config.adam_eps)
    optimizer = (optax.chain(optax.clip_by_global_norm(config.max_grad_norm), adam)
                 if config.max_grad_norm > 0 else adam)
    num_envs, unroll, unrolls = config.num_envs, config.unroll_length, config.unrolls_per_update
    make_policy = make_policy_fn(policy_net.apply, config.normalize_observations)

    def _normalize(stats, obs):
        return normalizer.normalize(stats, obs) if config.normalize_observations else obs

    def _env_step(params, obs_stats, bonus_state, carry, key):
        """One step of the B training envs, with the bonus on the true next state (zeros
        with bonus_in_rollout=false: `_rollout` scores it after the scan)."""
        env_state, episode_return, episode_rewarded = carry
        logits = policy_net.apply(params["policy"], _normalize(obs_stats, env_state.obs))
        raw_action = networks.sample_raw(key, logits)
        action = jnp.tanh(raw_action)
        next_state = train_env.step(env_state, action)
        next_obs = next_state.info["final_obs"]
        step_bonus = (bonus.compute(bonus_state, env_state.obs, action, next_obs)
                      if config.bonus_in_rollout else jnp.zeros(num_envs))
        truncation = next_state.info["truncation"]
        task_reward = next_state.metrics["task_reward"]
        transition = Transition(
            obs=env_state.obs, raw_action=raw_action, action=action,
            log_prob=networks.log_prob(logits, raw_action), reward=next_state.reward,
            bonus=step_bonus, terminated=next_state.done * (1.0 - truncation),
            done=next_state.done, next_obs=next_obs, task_reward=task_reward,
            nonfinite=next_state.info["nonfinite"])
        finished = episode_return + task_reward
        rewarded = jnp.maximum(episode_rewarded, (next_state.reward > 0).astype(jnp.float32))
        ended = next_state.done > 0
        episode_return = jnp.where(ended, 0.0, finished)
        episode_rewarded = jnp.where(ended, 0.0, rewarded)
        return (next_state, episode_return, episode_rewarded), (transition, (finished, rewarded))

    def _batch_bonus(bonus_state, data):
        """The bonus of a finished rollout ([U, T, B] leaves), scored one unroll at a time."""

        def one_unroll(arrays):  # [T, B, ...] each
            obs, action, next_obs = (x.reshape((unroll * num_envs,) + x.shape[2:]) for x in arrays)
            return bonus.compute(bonus_state, obs, action, next_obs).reshape(unroll, num_envs)

        return jax.lax.map(one_unroll, (data.obs, data.action, data.next_obs))

    def _rollout(params, obs_stats, bonus_state, env_state, episodes, key):
        """U unrolls of T steps: Transition leaves [U, T, B]. `episodes` is the running
        (return, rewarded) of each env's episode."""

        def one_unroll(carry, unroll_key):
            step = lambda c, k: _env_step(params, obs_stats, bonus_state, c, k)
            return jax.lax.scan(step, carry, jax.random.split(unroll_key, unroll))

        (env_state, *episodes), (data, (finished, rewarded)) = jax.lax.scan(
            one_unroll, (env_state, *episodes), jax.random.split(key, unrolls))
        if not config.bonus_in_rollout:
            data = data._replace(bonus=_batch_bonus(bonus_state, data))
        done = data.done > 0
        metrics = {"train/episode_return_sum": jnp.sum(jnp.where(done, finished, 0.0)),
                   "train/rewarded_episodes": jnp.sum(jnp.where(done, rewarded, 0.0)),
                   "train/episodes": done.sum().astype(jnp.float32),
                   "guard/nonfinite_share": data.nonfinite.mean()}
        return env_state, tuple(episodes), data, metrics

    loss_nets = losses.LossNetworks(policy_net.apply, value_net.apply, config.entropy_estimator,
                                    config.normalize_advantages)

    def _loss(params, obs_stats, batch, advantages, targets, hparams, key):
        return losses.ppo_loss(params, loss_nets, _normalize(obs_stats, batch.obs),
                               batch.raw_action, batch.log_prob, advantages, targets, hparams, key)

    def _update_minibatch(carry, inputs, obs_stats, hparams):
        params, opt_state = carry
        minibatch, key = inputs
        if config.gae_per_minibatch:  # Brax's way: the minibatch's sequences, current values
            batch, final_values = minibatch
            time_major = lambda x: jnp.swapaxes(x, 0, 1)  # [batch, T] <-> [T, batch]
            advantages, targets = jax.tree.map(time_major, jax.lax.stop_gradient(
                _sequence_advantages(params, obs_stats, jax.tree.map(time_major, batch),
                                     time_major(final_values), hparams)))
        else:
            batch, advantages, targets = minibatch
        grads, metrics = jax.grad(_loss, has_aux=True)(params, obs_stats, batch, advantages,
                                                        targets, hparams, key)
        metrics["train/grad_norm_policy"] = _norm(grads["policy"])
        metrics["train/grad_norm_value"] = _norm(grads["value"])
        updates, opt_state = optimizer.update(grads, opt_state, params)
        updates = jax.tree.map(lambda u: -hparams.learning_rate * u, updates)
        return (optax.apply_updates(params, updates), opt_state), metrics

    def _update_epoch(carry, key, sequences, obs_stats, hparams):
        """One pass over the batch in num_minibatches shuffled minibatches of sequences."""
        order = jax.random.permutation(key, config.batch_size * config.num_minibatches)
        shuffled = jax.tree.map(
            lambda x: x[order].reshape((config.num_minibatches, config.batch_size) + x.shape[1:]),
            sequences)
        # The minibatches' own keys (the entropy's resample) leave the permutation's key as it was.
        keys = jax.random.split(jax.random.fold_in(key, 1), config.num_minibatches)
        step = lambda c, inputs: _update_minibatch(c, inputs, obs_stats, hparams)
        return jax.lax.scan(step, carry, (shuffled, keys))

    estimator = ESTIMATORS[config.advantage_estimator]

    def _learning_reward(data, hparams):
        """T = R + beta * B, scaled: the reward the update learns from. With RND's two
        heads, [..., 2]: the scaled env reward, and the bonus for the intrinsic head."""
        if two_heads:
            return jnp.stack([hparams.reward_scaling * data.reward, data.bonus], axis=-1)
        return hparams.reward_scaling * (data.reward + hparams.bonus_scale * data.bonus)

    def _estimate(rewards, values, next_values, terminated, done, hparams):
        """Advantages [T, B] and value targets of one [T, B] unroll (or its sequences)."""
        if two_heads:
            return two_head_advantages(
                estimator, rewards, values, next_values, terminated, done,
                (hparams.discounting, hparams.intrinsic_discounting), hparams.gae_lambda,
                (hparams.extrinsic_scale, hparams.bonus_scale))
        return estimator(rewards, values, next_values, terminated, done, hparams.discounting,
                         hparams.gae_lambda)

    def _batch_values(params, obs_stats, obs):
        """V of a rollout's observations [U, T, B, obs], one unroll at a time (as
        `_batch_bonus` scores it): the hidden activations of the whole batch at once would
        take gigabytes (cartpole's preset: 5 seeds x 983,040 steps x 256 wide)."""
        return jax.lax.map(lambda o: value_net.apply(params["value"], _normalize(obs_stats, o)),
                           obs)

    def _advantages(params, obs_stats, data, hparams):
        """Advantages and value targets of time-major unrolls, leaves [U, T, B]."""
        values = _batch_values(params, obs_stats, data.obs)
        next_values = _batch_values(params, obs_stats, data.next_obs)
        rewards = _learning_reward(data, hparams)
        over_unrolls = jax.vmap(lambda *unroll: _estimate(*unroll, hparams))
        return over_unrolls(rewards, values, next_values, data.terminated, data.done)

    def _sequence_advantages(params, obs_stats, data, final_values, hparams):
        """Advantages of [T, b] sequences with the current value net, as Brax's loss has them.

        Inside a sequence, s'_t is s_{t+1} unless the episode ended at t, so V(s'_t) reuses
        V(s_{t+1}), which the loss computes anyway (XLA shares the two), and only the last
        step's V(s'_{T-1}) is new. Where an episode ended inside the sequence, V(s'_t) is
        `final_values`, computed once per batch before the epochs: it bootstraps time-outs
        only (a terminal step's is multiplied by 0), where Brax's own loss zeroes the step."""
        values = value_net.apply(params["value"], _normalize(obs_stats, data.obs))
        last = value_net.apply(params["value"], _normalize(obs_stats, data.next_obs[-1]))
        following = jnp.concatenate([values[1:], last[None]], axis=0)
        ended_inside = (data.done > 0).at[-1].set(False)
        if two_heads:
            ended_inside = ended_inside[..., None]
        next_values = jnp.where(ended_inside, final_values, following)
        rewards = _learning_reward(data, hparams)
        return _estimate(rewards, values, next_values, data.terminated, data.done, hparams)

    def _learn(params, opt_state, obs_stats, data, hparams, key):
        """Advantages (here, or per minibatch), then update_epochs x num_minibatches steps."""
        # [U, T, B, ...] -> sequences [U * B, T, ...], as Brax batches them.
        to_sequences = lambda x: jnp.swapaxes(x, 1, 2).reshape((-1, unroll) + x.shape[3:])
        if config.gae_per_minibatch:
            final_values = _batch_values(params, obs_stats, data.next_obs)
            sequences = jax.tree.map(to_sequences, (data, final_values))
        else:
            advantages, targets = _advantages(params, obs_stats, data, hparams)
            sequences = jax.tree.map(to_sequences, (data, advantages, targets))
        epoch = lambda c, k: _update_epoch(c, k, sequences, obs_stats, hparams)
        (params, opt_state), loss_metrics = jax.lax.scan(
            epoch, (params, opt_state), jax.random.split(key, config.update_epochs))
        return params, opt_state, {k: v.mean() for k, v in loss_metrics.items()}

    def _update_step(state: TrainState, hparams: HParams):
        """Rollout, bonus update, normaliser update, GAE, then epochs x minibatches."""
        key, key_rollout, key_bonus, key_epochs = jax.random.split(state.key, 4)
        env_state, (episode_return, episode_rewarded), data, rollout_metrics = _rollout(
            state.params, state.obs_stats, state.bonus_state, state.env_state,
            (state.episode_return, state.episode_rewarded), key_rollout)
        bonus_batch = BonusBatch(data.obs, data.action, data.next_obs, data.done)
        bonus_state, bonus_metrics = bonus.update(key_bonus, state.bonus_state, bonus_batch,
                                                  state.update_step, hparams)
        obs_stats = (normalizer.update(state.obs_stats, data.obs)
                     if config.normalize_observations else state.obs_stats)
        params, opt_state, metrics = _learn(state.params, state.opt_state, obs_stats, data,
                                            hparams, key_epochs)
        metrics.update(rollout_metrics)
        metrics.update(bonus_metrics)
        metrics["bonus/mean"] = data.bonus.mean()
        metrics["bonus/std"] = data.bonus.std()
        metrics["train/env_reward"] = data.reward.mean()
        state = state.replace(params=params, opt_state=opt_state, obs_stats=obs_stats,
                              env_state=env_state, bonus_state=bonus_state, key=key,
                              update_step=state.update_step + 1,
                              env_steps=state.env_steps + config.steps_per_update,
                              episode_return=episode_return, episode_rewarded=episode_rewarded)
        return state, metrics

    def _evaluate(policy_params, obs_stats, key):
        """Deterministic episodes on num_eval_envs fresh envs, inside the program."""
        env_state = eval_env.reset(jax.random.split(key, config.num_eval_envs))
        zeros = jnp.zeros(config.num_eval_envs)
        policy = make_policy(policy_params, obs_stats)

        def step(carry, _):
            env_state, ret, task_ret, length, alive = carry
            env_state = eval_env.step(env_state, policy(env_state.obs))
            ret = ret + alive * env_state.reward
            task_ret = task_ret + alive * env_state.metrics["task_reward"]
            length = length + alive
            alive = alive * (1.0 - env_state.done)
            return (env_state, ret, task_ret, length, alive), None

        init = (env_state, zeros, zeros, zeros, jnp.ones(config.num_eval_envs))
        (_, ret, task_ret, length, _), _ = jax.lax.scan(step, init, None, length=episode_length)
        return {"eval/episode_return": ret.mean(), "eval/episode_return_std": ret.std(),
                "eval/task_return": task_ret.mean(), "eval/task_return_std": task_ret.std(),
                "eval/episode_length": length.mean()}

    def init(key: jax.Array, hparams: HParams) -> TrainState:
        key, key_policy, key_value, key_env, key_bonus, key_warmup, key_bc = jax.random.split(key, 7)
        params = {"policy": policy_net.init(key_policy), "value": value_net.init(key_value)}
        obs_stats = normalizer.init(obs_size)
        if policy_init is not None:
            params["policy"], obs_stats = policy_init(key_bc, params["policy"], obs_stats)
        env_state = train_env.reset(jax.random.split(key_env, num_envs))
        bonus_state = bonus.init(key_bonus)
        # Algorithm 1, lines 5-6: one unroll of the initial policy seeds the bonus.
        key_warmup, key_steps = jax.random.split(key_warmup)
        step = lambda c, k: _env_step(params, obs_stats, bonus_state, c, k)
        (env_state, episode_return, episode_rewarded), (data, _) = jax.lax.scan(
            step, (env_state, jnp.zeros(num_envs), jnp.zeros(num_envs)),
            jax.random.split(key_steps, unroll))
        bonus_state = bonus.warmup(key_warmup, bonus_state,
                                   BonusBatch(data.obs, data.action, data.next_obs, data.done))
        return TrainState(params=params, opt_state=optimizer.init(params), obs_stats=obs_stats,
                          env_state=env_state, bonus_state=bonus_state, key=key,
                          update_step=jnp.zeros((), jnp.int32),
                          env_steps=jnp.asarray(num_envs * unroll, jnp.int32),
                          episode_return=episode_return, episode_rewarded=episode_rewarded)

    def _guarded_update(carry, _, hparams):
        """One update, unless this or an earlier one of the chunk went non-finite: from
        then on the state stays the last finite one, and the fault is reported."""
        state, fault = carry
        new_state, metrics = _update_step(state, hparams)
        fault = guard.first_fault(fault, guard.check(metrics, new_state.params,
                                                     new_state.obs_stats), state.update_step)
        state = jax.tree.map(lambda old, new: jnp.where(fault.code > 0, old, new), state, new_state)
        return (state, fault), metrics

    def advance(state: TrainState, hparams: HParams):
        """updates_per_eval updates. Returns (state, per-update mean metrics, EvalSnapshot).

        metrics["guard/fault"] is 0, or the code of the first non-finite quantity
        (agpo_jax.trainer.guard.FAULTS), and metrics["guard/fault_update"] its update; the
        state returned is then the one before that update."""
        (state, fault), metrics = jax.lax.scan(
            lambda c, x: _guarded_update(c, x, hparams), (state, guard.no_fault()), None,
            length=config.updates_per_eval)
        episodes = metrics["train/episodes"].sum()
        returns = metrics.pop("train/episode_return_sum").sum()
        rewarded = metrics.pop("train/rewarded_episodes").sum()
        metrics = {k: v.mean() for k, v in metrics.items()}
        metrics["train/episodes"] = episodes
        # Mean task return of the episodes that ended during this chunk (NaN if none did).
        metrics["train/episode_return"] = jnp.where(episodes > 0, returns / jnp.maximum(episodes, 1.0),
                                                    jnp.nan)
        # The share of those episodes in which the env reward was ever above 0: on a sparse
        # task, whether exploration finds the reward at all.
        metrics["train/rewarded_episode_share"] = jnp.where(
            episodes > 0, rewarded / jnp.maximum(episodes, 1.0), jnp.nan)
        key, key_eval = jax.random.split(state.key)
        metrics["env_steps"] = state.env_steps
        metrics["guard/fault"], metrics["guard/fault_update"] = fault.code, fault.update
        snapshot = EvalSnapshot(state.params["policy"], state.obs_stats, key_eval)
        return state.replace(key=key), metrics, snapshot

    def evaluate(snapshot: EvalSnapshot) -> Dict[str, jax.Array]:
        return _evaluate(snapshot.policy_params, snapshot.obs_stats, snapshot.key)

    def chunk(state: TrainState, hparams: HParams):
        """updates_per_eval updates, then one evaluation. Metrics: per-update means + eval."""
        state, metrics, snapshot = advance(state, hparams)
        metrics.update(evaluate(snapshot))
        return state, metrics

    def chunks(state: TrainState, hparams: HParams, batch: int):
        """`batch` chunks with their evals run in one batch: a scan of `advance`, then one
        vmapped `evaluate`. The numbers of `batch` calls of `chunk`. Returns (state,
        metrics, the EvalSnapshots the evals scored), leaves [batch, ...]."""

        def advance_keeping_snapshot(state, _):
            state, metrics, snapshot = advance(state, hparams)
            return state, (metrics, snapshot)

        state, (metrics, snapshots) = jax.lax.scan(advance_keeping_snapshot, state, None,
                                                   length=batch)
        metrics.update(jax.vmap(evaluate)(snapshots))
        return state, metrics, snapshots

    def train(key: jax.Array, hparams: HParams):
        """The whole run. Returns (final state, metrics with a leading [num_evals] axis).

        The numbers of a scan of `chunk`, with the evals run `config.eval_batch` at a time."""
        batch = config.eval_batch
        state, metrics = jax.lax.scan(lambda s, _: chunks(s, hparams, batch)[:2],
                                      init(key, hparams), None, length=config.num_evals // batch)
        return state, jax.tree.map(lambda x: x.reshape((config.num_evals,) + x.shape[2:]), metrics)

    def rollout_piece(state: TrainState):
        return _rollout(state.params, state.obs_stats, state.bonus_state, state.env_state,
                        (state.episode_return, state.episode_rewarded), state.key)[2]

    def bonus_piece(state: TrainState, data: Transition, hparams: HParams):
        batch = BonusBatch(data.obs, data.action, data.next_obs, data.done)
        return bonus.update(state.key, state.bonus_state, batch, state.update_step, hparams)

    def learn_piece(state: TrainState, data: Transition, hparams: HParams):
        return _learn(state.params, state.opt_state, state.obs_stats, data, hparams, state.key)

    def evaluate_piece(state: TrainState):
        return _evaluate(state.params["policy"], state.obs_stats, state.key)

    pieces = {"rollout": rollout_piece, "bonus_update": bonus_piece, "learn": learn_piece,
              "evaluate": evaluate_piece}
    return Trainer(init=init, chunk=chunk, advance=advance, evaluate=evaluate, chunks=chunks,
                   train=train,
                   policy_apply=policy_net.apply, config=config,
                   episode_length=episode_length, pieces=pieces)
