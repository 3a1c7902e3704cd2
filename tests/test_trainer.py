import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from agpo_jax import envs
from agpo_jax.config import TrainConfig
from agpo_jax.presets import preset
from agpo_jax.trainer import make_train, pieces
from agpo_jax.nn import networks, normalizer

SMALL = dict(num_envs=16, batch_size=16, unroll_length=10, num_minibatches=4, update_epochs=2,
             num_evals=2, num_eval_envs=4, policy_hidden=(16,), value_hidden=(16,))


def small_config(**overrides):
    return TrainConfig(**{**SMALL, "method": "ppo", "total_steps": 6_400, **overrides})


def one_chunk(trainer):
    """The jitted step of one chunk, its metrics without the [batch] axis."""
    def chunk(state, hparams):
        state, metrics, _ = trainer.step(state, hparams)
        return state, jax.tree.map(lambda x: x[0], metrics)
    return jax.jit(chunk)


def test_value_learns_constant_reward_probe():
    # Reward 1 each step, one constant observation, a time-out every 10 steps. Time-outs
    # bootstrap on V(s'), and s' looks like s, so the fixed point is V = 1 + gamma V.
    env = envs.make("probe_constant", length=10)
    config = small_config(env="probe_constant", total_steps=60_000, discounting=0.9,
                          normalize_observations=False, learning_rate=3e-3)
    state, _ = jax.jit(make_train(config, env).train)(jax.random.PRNGKey(0), config.hparams())
    value_net = networks.make_value_network(1, config.ppo.value_hidden)
    value = float(value_net.apply(state.params["value"], jnp.ones((1, 1)))[0])
    assert value == pytest.approx(1.0 / (1.0 - 0.9), rel=0.1)


def test_policy_learns_target_action_probe():
    env = envs.make("probe_target")
    config = small_config(env="probe_target", total_steps=80_000, learning_rate=3e-3,
                          normalize_observations=False, entropy_cost=0.0, unroll_length=1,
                          batch_size=64, num_envs=64, num_minibatches=4)
    trainer = make_train(config, env)
    state, metrics = jax.jit(trainer.train)(jax.random.PRNGKey(0), config.hparams())
    logits = pieces(config, env)["policy_apply"](state.params["policy"], jnp.array([[1.0], [-1.0]]))
    np.testing.assert_allclose(np.asarray(networks.mode(logits))[:, 0], [0.5, -0.5], atol=0.1)
    assert float(metrics["eval/episode_return"][-1]) > -0.02


@pytest.mark.slow
def test_ppo_learns_open_maze():
    config = TrainConfig(**{**preset("maze_open"), "env": "maze_open", "method": "ppo"})
    trainer = make_train(config, envs.make("maze_open"))
    _, metrics = jax.jit(trainer.train)(jax.random.PRNGKey(0), config.hparams())
    returns = np.asarray(metrics["train/episode_return"])
    # Random behaviour never reaches the goal in 300 steps (return -3); a learned policy
    # reaches it quickly (about +9).
    assert returns[0] < 0 and returns[-1] > 5.0, returns


def test_vmapped_seeds_equal_single_runs():
    config = small_config(env="probe_target")
    trainer = make_train(config, envs.make("probe_target"))
    keys = jax.random.split(jax.random.PRNGKey(3), 3)
    _, swept = jax.jit(jax.vmap(trainer.train, in_axes=(0, None)))(keys, config.hparams())
    single = jax.jit(trainer.train)
    for i in range(3):
        _, alone = single(keys[i], config.hparams())
        assert abs(float(alone["eval/episode_return"][1] - alone["eval/episode_return"][0])) > 1e-3
        for name in ("eval/episode_return", "train/policy_loss", "train/value_loss"):
            np.testing.assert_allclose(np.asarray(swept[name][i]), np.asarray(alone[name]),
                                       rtol=2e-4, atol=1e-5)


def test_chunks_equal_train_and_hparams_are_traced():
    config = small_config(env="maze")
    trainer = make_train(config, envs.make("maze"))
    key = jax.random.PRNGKey(1)
    _, whole = jax.jit(trainer.train)(key, config.hparams())
    state = jax.jit(trainer.init)(key, config.hparams())
    chunk = one_chunk(trainer)
    for i in range(config.num_evals):
        state, metrics = chunk(state, config.hparams())
        np.testing.assert_allclose(np.asarray(metrics["train/value_loss"]),
                                   np.asarray(whole["train/value_loss"][i]), rtol=1e-5)
    # A vmap over learning rates runs as one program; different rates give different runs.
    hp = config.hparams()
    sweep = jax.vmap(lambda rate: trainer.train(key, hp.replace(learning_rate=rate)))
    _, metrics = jax.jit(sweep)(jnp.array([1e-4, 1e-2]))
    assert not np.allclose(np.asarray(metrics["train/value_loss"][0]),
                           np.asarray(metrics["train/value_loss"][1]))


def test_train_batches_its_evals_with_the_numbers_of_chunk():
    """train runs its evals config.eval_batch at a time; each equals chunk's own eval.
    On a probe whose return moves with the policy and the eval key."""
    config = small_config(env="probe_target", num_envs=16, batch_size=16, num_minibatches=1,
                          unroll_length=4, num_evals=6, num_eval_envs=8,
                          total_steps=6 * 2 * 64, learning_rate=3e-2)
    assert config.eval_batch == 2  # 16 envs hold 2 evals of 8; 2 divides 6
    trainer = make_train(config, envs.make("probe_target"))
    key = jax.random.PRNGKey(5)
    _, whole = jax.jit(trainer.train)(key, config.hparams())
    state = jax.jit(trainer.init)(key, config.hparams())
    chunk = one_chunk(trainer)
    expected = []
    for i in range(config.num_evals):
        state, metrics = chunk(state, config.hparams())
        expected.append(float(metrics["eval/task_return"]))
        assert int(whole["env_steps"][i]) == int(metrics["env_steps"])
    np.testing.assert_allclose(np.asarray(whole["eval/task_return"]), expected, rtol=1e-5,
                               atol=1e-6)
    assert len({round(r, 4) for r in expected}) == config.num_evals  # the returns do move


def test_eval_batch_divides_the_evals_within_the_rollout():
    halfcheetah = TrainConfig(**{**preset("halfcheetah"), "env": "halfcheetah"})
    assert halfcheetah.eval_batch == 10  # 2048 envs // 128 = 16; 20's largest divisor <= 16
    cartpole = TrainConfig(**{**preset("cartpole_swingup_sparse"), "env": "cartpole_swingup_sparse"})
    assert cartpole.eval_batch == 10
    assert small_config(env="maze", num_envs=8, num_eval_envs=8, batch_size=8,
                        num_minibatches=1).eval_batch == 1


@pytest.mark.parametrize("method, detector", [("agpo", "iforest"), ("agpo", "ocsvm"),
                                             ("pofd", "iforest"), ("rnd", "iforest")])
def test_rollout_scores_every_step_with_the_bonus_of_its_transition(method, detector):
    # The rollout scores its [U, T, B] batch after the scan, one unroll of T * B rows at a
    # time; each step must get what the bonus gives that step's (s, a, s') alone.
    from agpo_jax.methods import _bonus_and_init
    config = small_config(env="maze", method=method, detector=detector, n_trees=5,
                          buffer_size=256, buffer_insert=32, ocsvm_samples=32, unroll_length=5)
    env = envs.make("maze")
    bonus, _ = _bonus_and_init(config, env, None)
    state = jax.jit(make_train(config, env, bonus).init)(jax.random.PRNGKey(3), config.hparams())
    data = jax.jit(pieces(config, env, bonus)["rollout"])(state)
    chex.assert_shape(data.bonus, (config.unrolls_per_update, 5, 16))
    chex.assert_trees_all_equal_shapes(data.obs, data.next_obs)
    assert float(jnp.std(data.bonus)) > 0  # the check would pass on constant bonuses
    # Step by step, each on its B rows, as a scan inside the rollout would score them.
    steps = jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]),
                         (data.obs, data.action, data.next_obs))
    per_step = jax.jit(lambda b, xs: jax.lax.map(lambda x: bonus.compute(b, *x), xs))
    np.testing.assert_allclose(np.asarray(data.bonus).reshape(-1, 16),
                               np.asarray(per_step(state.bonus_state, steps)),
                               rtol=1e-5, atol=1e-6)


def test_normalizer_matches_numpy():
    rng = np.random.default_rng(0)
    a, b = rng.normal(2.0, 3.0, (100, 4)), rng.normal(-1.0, 0.5, (50, 4))
    stats = normalizer.update(normalizer.update(normalizer.init(4), jnp.asarray(a)), jnp.asarray(b))
    both = np.concatenate([a, b])
    np.testing.assert_allclose(np.asarray(stats.mean), both.mean(0), rtol=1e-4)
    np.testing.assert_allclose(np.asarray(stats.var), both.var(0), rtol=1e-4)


def test_log_prob_matches_change_of_variables():
    logits = jnp.array([[0.3, -0.2, 0.1, 0.4]])
    raw = jnp.array([[0.5, -1.0]])
    mean, scale = networks.split_logits(logits)
    a = np.tanh(np.asarray(raw))
    gaussian = (-0.5 * ((raw - mean) / scale) ** 2 - jnp.log(scale) - 0.5 * np.log(2 * np.pi)).sum()
    expected = float(gaussian) - np.log(1 - a**2).sum()
    assert float(networks.log_prob(logits, raw)[0]) == pytest.approx(expected, rel=1e-5)


@pytest.mark.parametrize("overrides, message", [
    (dict(batch_size=10, num_minibatches=3, num_envs=16), "not a multiple of num_envs"),
    (dict(env="atari"), "unknown env 'atari'"),
    (dict(total_steps=100), "fewer than one update"),
    (dict(method="sac"), "unknown method"),
    (dict(discounting=1.5), "must lie in \\[0, 1\\]"),
    (dict(demo_mix="a,b"), "demo_mix"),
    (dict(max_grad_norm=-1.0), "max_grad_norm"),
    (dict(adam_eps=0.0), "adam_eps"),
])
def test_bad_config_is_named(overrides, message):
    # Through the resolve step, as the CLI and the harnesses build a config.
    from agpo_jax.resolve import resolve
    with pytest.raises(ValueError, match=message):
        resolve({**SMALL, "method": "ppo", "total_steps": 6_400, **overrides})
    registry = {"env", "demo_mix"} & set(overrides)  # a TrainConfig alone checks its fields
    if registry:
        from agpo_jax.methods import build
        with pytest.raises(ValueError, match=message):  # named again before anything is built
            build(small_config(**overrides, **({"method": "agpo"} if "demo_mix" in registry else {})))
    else:
        with pytest.raises(ValueError, match=message):
            small_config(**overrides)


def test_config_json_of_removed_fields_loads_or_is_refused_by_name():
    # A config.json of an earlier version is flat and may hold settings this one no
    # longer has: at the value whose behaviour is now the only one, it loads; at any
    # other it is refused by name.
    from agpo_jax.config import REMOVED
    old = dict(TrainConfig(env="maze").flat(), **REMOVED)
    assert TrainConfig.from_dict(old) == TrainConfig(env="maze")
    for name, off in REMOVED.items():
        changed = True if isinstance(off, bool) else 1
        with pytest.raises(ValueError, match=f"{name}={changed}.*no longer has"):
            TrainConfig.from_dict(dict(old, **{name: changed}))
    with pytest.raises(ValueError, match="unknown config field.*bogus"):
        TrainConfig.from_dict({"bogus": 1})


def test_config_groups_its_settings_and_round_trips_through_json():
    import json
    from agpo_jax.config import FIELDS, GROUPS, TRACED, HParams
    config = TrainConfig(env="maze", method="rnd", num_envs=32, batch_size=32, n_trees=7,
                         rnd_embedding=8, bc_epochs=3, demo_mix="", learning_rate=1e-3)
    assert (config.ppo.num_envs, config.agpo.n_trees, config.rnd.rnd_embedding,
            config.bc.bc_epochs) == (32, 7, 8, 3)
    saved = json.loads(json.dumps(config.to_dict()))
    assert set(GROUPS) <= set(saved) and saved["ppo"]["num_envs"] == 32
    assert TrainConfig.from_dict(saved) == config
    assert config.replace(n_trees=9).agpo.n_trees == 9 and config.agpo.n_trees == 7
    # Each setting has one flat name; the traced ones are HParams' leaves and nothing else.
    assert set(config.flat()) == set(FIELDS)
    assert [f for f in HParams.__dataclass_fields__] == list(TRACED)
    assert float(config.hparams().learning_rate) == pytest.approx(1e-3)
    assert "learning_rate" in TRACED and "num_envs" not in TRACED
    with pytest.raises(ValueError, match="config group 'ppo' must be a PPOConfig"):
        TrainConfig(ppo={"num_envs": 3})


def test_gradient_clipping_is_optional_and_brax_presets_turn_it_off():
    # Brax's PPO (and Playground's DM Control config) use optax.adam with no clipping;
    # PureJaxRL's (hopper's and walker2d's presets) clips the gradient's norm at 0.5, with
    # Adam's eps 1e-5.
    for env in ("halfcheetah", "reacher", "cartpole_swingup", "finger_spin"):
        assert (preset(env)["max_grad_norm"], preset(env)["adam_eps"]) == (0.0, 1e-8), env
    for env in ("hopper", "walker2d", "walker2d_sparse"):
        assert (preset(env)["max_grad_norm"], preset(env)["adam_eps"]) == (0.5, 1e-5), env
    key = jax.random.PRNGKey(0)
    runs = {}
    for norm in (0.0, 1e-3):
        config = small_config(env="maze", max_grad_norm=norm)
        _, metrics = jax.jit(make_train(config, envs.make("maze")).train)(key, config.hparams())
        runs[norm] = metrics
    # The pre-clipping norms are reported; a clip far below them changes the run.
    assert float(runs[0.0]["train/grad_norm_value"][0]) > 1e-3
    assert np.all(np.isfinite(np.asarray(runs[1e-3]["train/grad_norm_policy"])))
    assert not np.allclose(np.asarray(runs[0.0]["train/value_loss"]),
                           np.asarray(runs[1e-3]["train/value_loss"]))


def test_an_annealed_step_size_falls_linearly_over_the_run():
    # PureJaxRL's anneal_lr: update k of the run's N steps at learning_rate * (1 - k / N).
    from agpo_jax.trainer import ppo

    config = small_config(env="maze", anneal_learning_rate=True)
    hparams, n = config.hparams(), config.num_updates
    assert n == config.updates_per_eval * config.num_evals == 10
    rates = [float(ppo.annealed(config, hparams, jnp.asarray(k)).learning_rate) for k in (0, n - 1)]
    np.testing.assert_allclose(rates, [3e-4, 3e-4 / n], rtol=1e-6)
    assert ppo.annealed(small_config(env="maze"), hparams, jnp.asarray(n - 1)) is hparams
    key = jax.random.PRNGKey(0)
    losses = [np.asarray(jax.jit(make_train(c, envs.make("maze")).train)(key, c.hparams())[1]
                         ["train/value_loss"]) for c in (small_config(env="maze"), config)]
    assert not np.allclose(*losses)


def test_mujoco_presets_use_braxs_loss_unless_swept_to_purejaxrls():
    # The settings with which our PPO reached Brax's halfcheetah reference (ppo_vs_brax.md).
    brax_loss = dict(policy_init_scale=1.0, advantage_estimator="brax", gae_per_minibatch=True,
                     entropy_estimator="resample")
    defaults = {k: TrainConfig().get(k) for k in brax_loss}
    assert defaults != brax_loss
    for env in ("halfcheetah", "halfcheetah_sparse", "reacher"):
        assert {k: preset(env)[k] for k in brax_loss} == brax_loss, env
        TrainConfig(**{**preset(env), "env": env})  # the preset is a valid config
    # hopper's, walker2d's and swimmer's sweeps chose PureJaxRL's settings, with their own
    # init and estimator; the sparse walker takes its dense task's choice
    for env in ("hopper", "walker2d", "walker2d_sparse", "swimmer"):
        assert (preset(env)["policy_init_scale"], preset(env)["advantage_estimator"],
                preset(env)["gae_per_minibatch"]) == (0.01, "gae", False), env
        TrainConfig(**{**preset(env), "env": env})
    for env in ("cartpole_swingup", "cartpole_swingup_sparse", "finger_spin", "maze"):
        assert not set(brax_loss) & set(preset(env)), env


def _one_learn(**overrides):
    """The param leaves after one rollout and one learn step on the maze."""
    config = small_config(env="maze", **overrides)
    trainer = make_train(config, envs.make("maze"))
    parts = pieces(config, envs.make("maze"))
    state = jax.jit(trainer.init)(jax.random.PRNGKey(4), config.hparams())
    data = jax.jit(parts["rollout"])(state)
    params, _, _ = jax.jit(parts["learn"])(state, data, config.hparams())
    return jax.tree.leaves(params)


@pytest.mark.parametrize("estimator", ["gae", "brax"])
def test_per_minibatch_advantages_are_brax_s_recompute(estimator):
    # One minibatch, one epoch: the value net has not moved yet, so recomputing the
    # advantages inside the minibatch gives the same update as computing them once.
    single = dict(num_minibatches=1, update_epochs=1, batch_size=16, advantage_estimator=estimator)
    once = _one_learn(**single)
    inside = _one_learn(**single, gae_per_minibatch=True)
    chex.assert_trees_all_close(once, inside, rtol=1e-4, atol=1e-6)
    # Several minibatches: later ones see the updated value net, so the runs part.
    parted = zip(_one_learn(), _one_learn(gae_per_minibatch=True))
    assert not all(np.allclose(np.asarray(a), np.asarray(b)) for a, b in parted)


def test_brax_estimator_changes_the_update_and_unknown_ones_are_named():
    gae, brax = _one_learn(), _one_learn(advantage_estimator="brax")
    assert not all(np.allclose(np.asarray(a), np.asarray(b)) for a, b in zip(gae, brax))
    with pytest.raises(ValueError, match="advantage_estimator"):
        small_config(advantage_estimator="vtrace")


def test_policy_init_scale_sets_the_last_layer_and_is_checked():
    obs = jax.random.normal(jax.random.PRNGKey(0), (256, 2))
    spreads = []
    for scale in (0.01, 1.0):
        config = small_config(env="maze", policy_init_scale=scale)
        trainer = make_train(config, envs.make("maze"))
        policy_apply = pieces(config, envs.make("maze"))["policy_apply"]
        state = jax.jit(trainer.init)(jax.random.PRNGKey(5), config.hparams())
        spreads.append(float(jnp.std(policy_apply(state.params["policy"], obs))))
    assert 8 < spreads[1] / spreads[0] < 12  # a variance factor: weights scale by sqrt(100)
    with pytest.raises(ValueError, match="policy_init_scale"):
        small_config(policy_init_scale=0.0)


def test_the_bonus_is_read_apart_on_rewarded_and_unrewarded_steps():
    """chunk_metrics sums each update's bonus (and any other quantity given to
    where_rewarded) and step counts on the steps with an env reward above 0 and on the
    others, then divides: a chunk mean per kind of step, NaN where a chunk had none."""
    import jax.numpy as jnp
    import numpy as np

    from agpo_jax.bonuses.base import where_rewarded
    from agpo_jax.trainer.ppo import chunk_metrics

    updates = [dict(reward=jnp.array([[0.0, 1.0], [0.0, 0.5]]),
                    bonus=jnp.array([[0.2, 0.1], [0.4, 0.3]])),
               dict(reward=jnp.zeros((2, 2)), bonus=jnp.full((2, 2), 0.6))]
    split = lambda u: {**where_rewarded("bonus", u["bonus"], u["reward"]),
                       **where_rewarded("agpo/quality", 1.0 - u["bonus"], u["reward"])}
    stacked = {k: jnp.stack([split(u)[k] for u in updates]) for k in split(updates[0])}
    common = {"train/episodes": jnp.array([1.0, 1.0]), "train/episode_return_sum": jnp.ones(2),
              "train/rewarded_episodes": jnp.zeros(2)}
    out = chunk_metrics({**stacked, **common})
    assert float(out["bonus/on_rewarded_steps"]) == pytest.approx(0.2)   # (0.1 + 0.3) / 2
    assert float(out["bonus/off_rewarded_steps"]) == pytest.approx((0.2 + 0.4 + 4 * 0.6) / 6)
    assert float(out["agpo/quality/on_rewarded_steps"]) == pytest.approx(0.8)
    never = {k: jnp.stack([split(updates[1])[k]] * 2) for k in stacked}
    assert np.isnan(float(chunk_metrics({**never, **common})["bonus/on_rewarded_steps"]))
    assert {k for k in out if k.startswith("agpo/")} == {"agpo/quality/on_rewarded_steps",
                                                           "agpo/quality/off_rewarded_steps"}
    assert {k for k in out if k.startswith("bonus/")} == {"bonus/on_rewarded_steps",
                                                            "bonus/off_rewarded_steps"}


@pytest.mark.gpu
def test_an_agpo_run_repeats_bit_for_bit_once_its_reservoir_is_full():
    """The same key and config train the same run, also once D_q is full and the rows
    offered draw repeated slots (a scatter with repeated indices would leave the GPU's
    choice): thousands of rows a refit, as the MuJoCo presets offer. (On a CPU the resumed
    runs of test_reliability.py compare runs bit for bit.)"""
    from agpo_jax.methods import build
    config = small_config(env="maze", method="agpo", n_trees=5, refit_every=1, num_envs=256,
                          batch_size=256, buffer_size=2048, buffer_insert=2048,
                          total_steps=20 * 10_240)
    train = jax.jit(build(config).train)
    runs = [train(jax.random.PRNGKey(3), config.hparams()) for _ in range(2)]
    assert int(runs[0][0].bonus_state.buffer.head) > 4 * config.agpo.buffer_size
    for a, b in zip(jax.tree.leaves(runs[0]), jax.tree.leaves(runs[1])):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
