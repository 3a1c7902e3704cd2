"""Our PPO update against Brax's, on the same data and the same weights.

With advantage_estimator="brax" and gae_per_minibatch=true our loss is meant to be
Brax's `ppo.losses.compute_ppo_loss` (without the entropy term, which Brax estimates
from a fresh sample). The test copies our weights into Brax's networks, builds Brax's
Transition from our rollout layout, and compares the losses and gradient norms of one
update of one minibatch.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from agpo_jax.config import TrainConfig
from agpo_jax.envs.base import Env, State
from agpo_jax.nn import normalizer
from agpo_jax.trainer import Transition, make_train, pieces

OBS, ACT, T, B = 4, 2, 6, 8


class Drift(Env):
    """obs' = obs + 0.1 * [a, a]; enough to build a trainer (the test brings its own data).

    The config names the maze only to pass validation; make_train takes this env."""

    observation_size, action_size, episode_length = OBS, ACT, 1000

    def reset(self, key):
        zero = jnp.zeros(())
        return State(physics=zero, obs=jax.random.normal(key, (OBS,)), reward=zero, done=zero,
                     metrics={"task_reward": zero})

    def step(self, state, action):
        obs = state.obs + 0.1 * jnp.concatenate([action, action])
        reward = -jnp.sum(obs**2)
        return state.replace(obs=obs, reward=reward, metrics={"task_reward": reward})


def _data(key, terminate):
    """A time-major unroll [1, T, B]: next_obs[t] = obs[t+1] inside each env's sequence, and
    where `terminate`, one env's episode ends at step 2 and the next one starts."""
    k1, k2, k3, k4, k5 = jax.random.split(key, 5)
    states = jax.random.normal(k1, (T + 1, B, OBS))
    obs, next_obs = states[:-1], states[1:]
    done = jnp.zeros((T, B))
    if terminate:
        done = done.at[2, 0].set(1.0)
        next_obs = next_obs.at[2, 0].set(jax.random.normal(k5, (OBS,)))  # the terminal state
    raw = jax.random.normal(k2, (T, B, ACT))
    log_prob = jax.random.normal(k3, (T, B)) * 0.3 - 2.0
    reward = jax.random.normal(k4, (T, B))
    leaf = lambda x: x[None]
    return Transition(obs=leaf(obs), raw_action=leaf(raw), action=leaf(jnp.tanh(raw)),
                      log_prob=leaf(log_prob), reward=leaf(reward), bonus=leaf(0 * reward),
                      terminated=leaf(done), done=leaf(done), next_obs=leaf(next_obs),
                      task_reward=leaf(reward), nonfinite=leaf(0 * reward))


def _to_brax(params):
    """Our flax MLP params (Dense_i) as Brax's (hidden_i)."""
    layers = params["params"]
    return {"params": {f"hidden_{i}": layers[f"Dense_{i}"] for i in range(len(layers))}}


def _losses(terminate, estimator="brax", per_minibatch=True):
    """(our learn piece's metrics, Brax's loss metrics, Brax's gradients' norms)."""
    from brax.training.acme import running_statistics
    from brax.training.agents.ppo import losses as brax_losses
    from brax.training.agents.ppo import networks as brax_networks
    from brax.training import types as brax_types

    config = TrainConfig(env="maze", num_envs=B, batch_size=B, num_minibatches=1,
                         unroll_length=T, update_epochs=1, entropy_cost=0.0,
                         advantage_estimator=estimator, gae_per_minibatch=per_minibatch,
                         policy_init_scale=1.0, policy_hidden=(16, 16), value_hidden=(32, 32),
                         discounting=0.9, gae_lambda=0.8, reward_scaling=2.0, clip_epsilon=0.2,
                         num_evals=1, num_eval_envs=2, total_steps=B * T)
    trainer = make_train(config, Drift())
    hparams = config.hparams()
    state = trainer.init(jax.random.PRNGKey(0), hparams)
    data = _data(jax.random.PRNGKey(1), terminate)
    # Statistics that do not clip (ours clips normalised obs at 10; Brax's does not).
    stats = normalizer.from_data(jnp.concatenate([data.obs, data.next_obs]))
    state = state.replace(obs_stats=stats)
    _, _, ours = jax.jit(pieces(config, Drift())["learn"])(state, data, hparams)

    networks = brax_networks.make_ppo_networks(
        OBS, ACT, preprocess_observations_fn=running_statistics.normalize,
        policy_hidden_layer_sizes=(16, 16), value_hidden_layer_sizes=(32, 32))
    brax_stats = running_statistics.init_state(jnp.zeros(OBS)).replace(
        mean=stats.mean, std=jnp.sqrt(stats.var + 1e-8))
    seq = lambda x: jnp.swapaxes(x[0], 0, 1)  # [1, T, B, ...] -> Brax's [B, T, ...]
    truncation = jnp.zeros((B, T))
    # Brax's sequence holds s_{t+1} as the next step's observation: after an episode ends
    # that is the new episode's first state, which Brax's termination mask keeps out.
    brax_data = brax_types.Transition(
        observation=seq(data.obs), action=seq(data.action), reward=seq(data.reward),
        discount=1.0 - seq(data.done), next_observation=seq(data.next_obs),
        extras={"policy_extras": {"raw_action": seq(data.raw_action),
                                  "log_prob": seq(data.log_prob),
                                  # only for Brax's KL metric
                                  "distribution_params": jnp.zeros((B, T, 2 * ACT))},
                "state_extras": {"truncation": truncation}})
    params = brax_losses.PPONetworkParams(policy=_to_brax(state.params["policy"]),
                                          value=_to_brax(state.params["value"]))

    def loss(p):
        return brax_losses.compute_ppo_loss(
            p, brax_stats, brax_data, jax.random.PRNGKey(2), networks, entropy_cost=0.0,
            discounting=0.9, reward_scaling=2.0, gae_lambda=0.8, clipping_epsilon=0.2,
            normalize_advantage=True, vf_coefficient=config.ppo.value_cost)

    grads, theirs = jax.grad(loss, has_aux=True)(params)
    norm = lambda tree: float(jnp.sqrt(sum(jnp.sum(g**2) for g in jax.tree.leaves(tree))))
    return config, ours, theirs, norm(grads.policy), norm(grads.value)


@pytest.mark.parametrize("terminate", [False, True])
def test_our_brax_mode_loss_is_braxs(terminate):
    config, ours, theirs, policy_norm, value_norm = _losses(terminate)
    np.testing.assert_allclose(ours["train/policy_loss"], theirs["policy_loss"], rtol=1e-5, atol=1e-6)
    # Brax's v_loss is 0.5 * vf_coefficient * mse; ours logs 0.5 * mse and weighs it by value_cost.
    np.testing.assert_allclose(config.ppo.value_cost * ours["train/value_loss"], theirs["v_loss"],
                               rtol=1e-5)
    np.testing.assert_allclose(ours["train/grad_norm_policy"], policy_norm, rtol=1e-4)
    np.testing.assert_allclose(ours["train/grad_norm_value"], value_norm, rtol=1e-4)


def test_our_default_advantages_differ_from_braxs():
    """The comparison can tell: GAE's advantages (our default) give another policy loss."""
    _, ours, theirs, _, _ = _losses(False, estimator="gae", per_minibatch=False)
    assert abs(float(ours["train/policy_loss"]) - float(theirs["policy_loss"])) > 1e-3


def test_resampled_entropy_reaches_the_policy_mean():
    """Brax's entropy estimate samples afresh, so its tanh term pulls the mean towards 0;
    at the rollout's stored action the mean gets no gradient from the entropy."""
    from agpo_jax.nn import networks

    logits = jnp.array([[1.5, -0.5, 0.2, 0.1]])  # mean (1.5, -0.5), pre-softplus scales
    stored = jnp.array([[0.3, 0.4]])
    key = jax.random.PRNGKey(3)
    at_rollout = jax.grad(lambda l: networks.entropy(l, stored).sum())(logits)
    resampled = jax.grad(lambda l: networks.entropy(l, networks.sample_raw(key, l)).sum())(logits)
    np.testing.assert_allclose(at_rollout[0, :2], 0.0)
    assert np.all(np.abs(resampled[0, :2]) > 1e-3)
    assert float(resampled[0, 0]) < 0  # a positive mean is pulled down, out of saturation


@pytest.mark.parametrize("estimator", ["rollout", "resample"])
def test_entropy_estimator_in_the_update(estimator):
    """The logged entropy is taken at the rollout's raw actions, or at fresh samples.

    The rollout's raw actions are set far out in tanh's saturation (u = 6), where the
    squashed entropy's one-sample estimate is about -10 per action dimension lower than at
    the policy's own samples (scale near 0.7)."""
    from agpo_jax.nn import networks

    config = TrainConfig(env="maze", num_envs=B, batch_size=B, num_minibatches=2,
                         unroll_length=T, update_epochs=1, entropy_cost=0.1,
                         entropy_estimator=estimator, num_evals=1, num_eval_envs=2,
                         total_steps=2 * B * T, policy_hidden=(16,), value_hidden=(16,))
    trainer, parts = make_train(config, Drift()), pieces(config, Drift())
    hparams = config.hparams()
    state = trainer.init(jax.random.PRNGKey(0), hparams)
    data = parts["rollout"](state)
    data = data._replace(raw_action=jnp.full_like(data.raw_action, 6.0))
    _, _, metrics = parts["learn"](state, data, hparams)
    logits = parts["policy_apply"](state.params["policy"],
                                   normalizer.normalize(state.obs_stats, data.obs))
    at_rollout = float(jnp.mean(networks.entropy(logits, data.raw_action)))
    fresh = networks.sample_raw(jax.random.PRNGKey(9), logits)
    at_samples = float(jnp.mean(networks.entropy(logits, fresh)))
    assert at_samples - at_rollout > 15.0
    expected = at_rollout if estimator == "rollout" else at_samples
    np.testing.assert_allclose(float(metrics["train/entropy"]), expected, atol=1.0)
