"""Unit tests for each bonus, on small synthetic batches (no training loop)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from agpo_jax.bonuses import BonusBatch, make_agpo_bonus, make_pofd_bonus, make_rnd_bonus
from agpo_jax.config import TrainConfig
from agpo_jax.demos import resolve_demos
from agpo_jax.trainer import bc
from agpo_jax.nn import networks

OBS, ACT = 2, 2


@pytest.fixture(scope="module")
def demos():
    return resolve_demos(TrainConfig(), OBS, ACT)


def random_batch(key, shape=(2, 5, 8)):
    k1, k2, k3 = jax.random.split(key, 3)
    return BonusBatch(obs=jax.random.uniform(k1, shape + (OBS,)),
                      action=jax.random.uniform(k2, shape + (ACT,), minval=-1, maxval=1),
                      next_obs=jax.random.uniform(k3, shape + (OBS,)), done=jnp.zeros(shape))


@pytest.mark.parametrize("detector", ["iforest", "ocsvm"])
def test_agpo_shapes_ranges_and_demo_preference(demos, detector):
    config = TrainConfig(detector=detector, n_trees=25, ocsvm_samples=256, buffer_size=1024,
                         buffer_insert=64)
    bonus = make_agpo_bonus(config, demos.pairs(), OBS)
    state = jax.jit(bonus.init)(jax.random.PRNGKey(0))
    state = jax.jit(bonus.warmup)(jax.random.PRNGKey(1), state, random_batch(jax.random.PRNGKey(2)))
    batch = random_batch(jax.random.PRNGKey(3), (64,))
    b = np.asarray(bonus.compute(state, batch.obs, batch.action, batch.next_obs))
    assert b.shape == (64,) and b.std() > 0.01  # it tells the pairs apart
    # A_d: demo pairs are less anomalous than random pairs (1 - A_d is higher).
    from agpo_jax.bonuses.agpo import make_detector, score_standardized
    det = make_detector(config)
    demo_anomaly = np.asarray(score_standardized(det, state.demo_detector, jnp.asarray(demos.pairs())))
    rng = np.random.default_rng(0)
    random_pairs = np.c_[rng.uniform(0, 1, (2000, OBS)), rng.uniform(-1, 1, (2000, ACT))]
    random_anomaly = np.asarray(score_standardized(det, state.demo_detector,
                                                   jnp.asarray(random_pairs, jnp.float32)))
    # The chance that a demo pair scores below a random one (AUC), whatever the scores' spread.
    auc = np.mean(demo_anomaly[:, None] < random_anomaly[None, :])
    assert auc > 0.75, auc


def test_agpo_reads_its_factors_apart_on_rewarded_rows(demos):
    """With the env reward in the batch, AGPO's update sums A_q and 1 - A_d over its sampled
    rows with a reward above 0 and the others; the two parts make up the factors' means."""
    from agpo_jax.bonuses.agpo import DIAGNOSTIC_ROWS
    config = TrainConfig(n_trees=10, buffer_size=512, buffer_insert=64)
    bonus = make_agpo_bonus(config, demos.pairs(), OBS)
    state = bonus.warmup(jax.random.PRNGKey(1), bonus.init(jax.random.PRNGKey(0)),
                         random_batch(jax.random.PRNGKey(2)))
    batch = random_batch(jax.random.PRNGKey(3))
    # the reward is paid where the next state's first coordinate is above 0.5
    rewarded = batch._replace(reward=(batch.next_obs[..., 0] > 0.5).astype(jnp.float32))
    _, metrics = bonus.update(jax.random.PRNGKey(4), state, rewarded, jnp.asarray(0), config.hparams())
    for name in ("quality", "demo_likeness"):
        on, off = metrics[f"agpo/{name}/rewarded_sum"], metrics[f"agpo/{name}/unrewarded_sum"]
        steps = metrics[f"agpo/{name}/rewarded_steps"] + metrics[f"agpo/{name}/unrewarded_steps"]
        assert float(steps) == DIAGNOSTIC_ROWS
        assert 0 < float(metrics[f"agpo/{name}/rewarded_steps"]) < DIAGNOSTIC_ROWS
        assert float(on + off) / DIAGNOSTIC_ROWS == pytest.approx(float(metrics[f"agpo/{name}_mean"]), rel=1e-5)
    _, plain = bonus.update(jax.random.PRNGKey(4), state, batch, jnp.asarray(0), config.hparams())
    assert not any(k.endswith("rewarded_sum") for k in plain)  # no reward given, no split


def test_agpo_refits_quality_detector_only_on_refit_steps(demos):
    config = TrainConfig(n_trees=10, buffer_size=512, buffer_insert=64, refit_every=3)
    bonus = make_agpo_bonus(config, demos.pairs(), OBS)
    state = bonus.warmup(jax.random.PRNGKey(1), bonus.init(jax.random.PRNGKey(0)),
                         random_batch(jax.random.PRNGKey(2)))
    update = jax.jit(bonus.update)
    demo_before = state.demo_detector
    changed = []
    for step in range(6):
        new_state, metrics = update(jax.random.PRNGKey(10 + step), state,
                                    random_batch(jax.random.PRNGKey(20 + step)), jnp.int32(step),
                                    config.hparams())
        same = jax.tree.all(jax.tree.map(lambda a, b: bool(jnp.array_equal(a, b)),
                                         state.quality_detector, new_state.quality_detector))
        changed.append(not same)
        state = new_state
    # refit when (update_index + 1) % 3 == 0: steps 2 and 5.
    assert changed == [False, False, True, False, False, True]
    assert jax.tree.all(jax.tree.map(lambda a, b: bool(jnp.array_equal(a, b)),
                                     demo_before, state.demo_detector))  # A_d never changes
    # The warm-up rows left D_q after its first fit (Algorithm 1, line 7): 6 updates' rows.
    assert float(metrics["detector/buffer_fill"]) == pytest.approx(6 * 64 / 512)


def test_pofd_discriminator_separates_demos_from_random_actions(demos):
    config = TrainConfig(method="pofd", disc_steps=200, disc_batch=256, disc_learning_rate=3e-3)
    bonus = make_pofd_bonus(config, demos.pairs())
    state = bonus.init(jax.random.PRNGKey(0))
    rng = np.random.default_rng(0)
    idx = rng.integers(0, demos.num_pairs, 4096)
    # "Policy" pairs: demo states with uniformly random actions.
    policy = BonusBatch(obs=jnp.asarray(demos.obs[idx]),
                        action=jnp.asarray(rng.uniform(-1, 1, (4096, ACT)), jnp.float32),
                        next_obs=jnp.asarray(demos.obs[idx]), done=jnp.zeros(4096))
    state, metrics = jax.jit(bonus.update)(jax.random.PRNGKey(1), state, policy, jnp.int32(0),
                                           config.hparams())
    assert float(metrics["pofd/disc_accuracy"]) > 0.75
    demo_bonus = bonus.compute(state, jnp.asarray(demos.obs), jnp.asarray(demos.action), None)
    policy_bonus = bonus.compute(state, policy.obs, policy.action, None)
    assert float(demo_bonus.mean()) > float(policy_bonus.mean()) + 0.3


def test_rnd_bonus_falls_on_often_seen_states():
    config = TrainConfig(method="rnd", rnd_steps=50, rnd_batch=128, rnd_learning_rate=3e-3)
    bonus = make_rnd_bonus(config, OBS, num_envs=8)
    state = bonus.init(jax.random.PRNGKey(0))
    seen = BonusBatch(obs=jnp.zeros((4, 5, 8, OBS)), action=jnp.zeros((4, 5, 8, ACT)),
                      next_obs=0.2 + 0.02 * jax.random.normal(jax.random.PRNGKey(1), (4, 5, 8, OBS)),
                      done=jnp.zeros((4, 5, 8)))
    state = bonus.warmup(jax.random.PRNGKey(2), state,
                         random_batch(jax.random.PRNGKey(3), (4, 5, 8)))
    probe = jnp.full((1, OBS), 0.2)
    novel = jnp.full((1, OBS), 0.9)
    update = jax.jit(bonus.update)
    first = float(bonus.compute(state, None, None, probe)[0])
    losses = []
    for step in range(10):
        state, metrics = update(jax.random.PRNGKey(step), state, seen, jnp.int32(step),
                                config.hparams())
        losses.append(float(metrics["rnd/predictor_loss"]))
    after = float(bonus.compute(state, None, None, probe)[0])
    # The predictor catches up on the seen state; an unseen one stays surprising.
    assert after < 0.5 * first, (first, after)
    assert float(bonus.compute(state, None, None, novel)[0]) > 2.0 * after
    assert losses[-1] < 0.5 * losses[0], losses


def test_bc_lowers_its_l2_loss(demos):
    config = TrainConfig(method="ppo_bc", bc_epochs=10)
    policy = networks.make_policy_network(OBS, ACT, config.ppo.policy_hidden)
    init = bc.make_bc_init(config, policy.apply, demos.obs, demos.action)
    params = policy.init(jax.random.PRNGKey(0))
    from agpo_jax.nn import normalizer
    stats = normalizer.from_data(jnp.asarray(demos.obs))
    before = float(bc.bc_loss(policy.apply, params, stats, demos.obs, demos.action))
    trained, trained_stats = jax.jit(init)(jax.random.PRNGKey(1), params, normalizer.init(OBS))
    after = float(bc.bc_loss(policy.apply, trained, trained_stats, demos.obs, demos.action))
    assert after < 0.85 * before  # the demos mix noisy sources, so part of the loss is noise
    # The normaliser handed to PPO is the demos' (kept consistent between the phases).
    np.testing.assert_allclose(np.asarray(trained_stats.mean), demos.obs.mean(0), rtol=1e-4)


@pytest.mark.parametrize("detector", ["iforest", "ocsvm"])
def test_agpo_compute_is_quality_of_next_state_times_demo_likeness(demos, detector):
    """B(s, a, s') = A_q(s') (1 - A_d(s, a)), Eq. (11), with s and s' far apart, so that
    scoring A_q on s (or A_d instead of 1 - A_d) gives other numbers."""
    from agpo_jax.bonuses.agpo import make_detector, score_standardized
    config = TrainConfig(detector=detector, n_trees=50, ocsvm_samples=256, buffer_size=2048,
                         buffer_insert=2048)
    bonus = make_agpo_bonus(config, demos.pairs(), OBS)
    state = jax.jit(bonus.init)(jax.random.PRNGKey(0))
    rows = np.random.default_rng(0).choice(demos.num_pairs, 256, replace=False)
    obs, action = jnp.asarray(demos.obs[rows]), jnp.asarray(demos.action[rows])
    visited = obs[None] + 0.01 * jax.random.normal(jax.random.PRNGKey(4), (8,) + obs.shape)
    batch = BonusBatch(obs=visited, action=jnp.zeros(visited.shape[:-1] + (ACT,)),
                       next_obs=visited, done=jnp.zeros(visited.shape[:-1]))
    state = jax.jit(bonus.warmup)(jax.random.PRNGKey(1), state, batch)
    next_obs = obs + 3.0  # never visited: A_q near 1, where A_q(s) is low
    b = np.asarray(bonus.compute(state, obs, action, next_obs))
    det = make_detector(config)
    quality_next = np.asarray(score_standardized(det, state.quality_detector, next_obs))
    quality_here = np.asarray(score_standardized(det, state.quality_detector, obs))
    demo_like = 1.0 - np.asarray(score_standardized(det, state.demo_detector,
                                                    jnp.concatenate([obs, action], -1)))
    # Raw scores (the default) span less of [0, 1] than calibrated ones: measured 0.20
    # (iforest) and 0.49 (ocsvm) between A_q(s') and A_q(s).
    assert quality_next.mean() > quality_here.mean() + 0.15
    assert demo_like.mean() > 0.3
    np.testing.assert_allclose(b, quality_next * demo_like, rtol=1e-5, atol=1e-6)
    assert np.abs(b - quality_here * demo_like).mean() > 0.05      # A_q on s would show
    assert np.abs(b - quality_next * (1 - demo_like)).mean() > 0.05  # A_d for 1 - A_d would show


@pytest.mark.parametrize("detector", ["iforest", "ocsvm"])
def test_agpo_bonus_is_higher_on_demo_pairs_than_off_them(demos, detector):
    """The same states and next states, the demos' actions against uniformly random ones,
    with A_q fitted far away so that it is near 1 on both."""
    config = TrainConfig(detector=detector, n_trees=50, ocsvm_samples=256, buffer_size=1024,
                         buffer_insert=64)
    bonus = make_agpo_bonus(config, demos.pairs(), OBS)
    state = jax.jit(bonus.init)(jax.random.PRNGKey(0))
    far = 5.0 + 0.01 * jax.random.normal(jax.random.PRNGKey(3), (4, 16, OBS))
    state = jax.jit(bonus.warmup)(jax.random.PRNGKey(1), state,
                                  BonusBatch(far, jnp.zeros((4, 16, ACT)), far, jnp.zeros((4, 16))))
    obs, action = jnp.asarray(demos.obs), jnp.asarray(demos.action)
    random_action = jax.random.uniform(jax.random.PRNGKey(5), action.shape, minval=-1, maxval=1)
    on = np.asarray(bonus.compute(state, obs, action, obs + 0.05))
    off = np.asarray(bonus.compute(state, obs, random_action, obs + 0.05))
    # State by state, the demo's action earns more than a random one: measured in 75% of
    # the states with either detector, raw or calibrated (the map is monotone).
    share = float(np.mean(on > off))
    assert share > 0.7, share
    assert on.mean() > off.mean()


def test_reservoir_keeps_a_uniform_sample_of_everything_offered():
    from agpo_jax.bonuses import replay
    buffer = replay.init(100, 1)
    insert = jax.jit(replay.insert_reservoir)
    for i in range(50):  # 50 batches of 20 rows, valued by their batch
        buffer = insert(jax.random.PRNGKey(i), buffer, jnp.full((20, 1), float(i)))
    kept = np.asarray(buffer.data[:, 0])
    assert int(buffer.count) == 100 and int(buffer.head) == 1000
    # A ring would hold batches 45-49 only; a reservoir spreads over all 50 (mean 24.5).
    assert kept.min() < 10 and abs(kept.mean() - 24.5) < 5


def test_reservoir_rows_of_one_call_never_share_a_slot():
    """Rows of one offer that draw the same slot: only the last is written there (as
    Algorithm R, one row after another, leaves it), so the scatter has no repeated index,
    whose outcome a GPU leaves to chance."""
    from agpo_jax.bonuses import replay
    full = replay.insert(replay.init(64, 1), jnp.zeros((64, 1)))
    full = full.replace(head=jnp.asarray(64, jnp.int32))
    k = 512  # far more rows than slots: many draw the same one
    slots = np.asarray(replay.reservoir_slots(jax.random.PRNGKey(0), full, k))
    kept = slots[slots < 64]
    assert len(kept) == len(set(kept.tolist())) and len(kept) > 20
    # the same draws without the rule: repeats, each slot kept by the last row drawing it
    capacity, offered = 64, 64 + np.arange(k)
    raw = np.asarray(jax.random.randint(jax.random.PRNGKey(0), (k,), 0, jnp.asarray(offered) + 1))
    raw = np.where(raw < capacity, raw, capacity)
    assert len(raw[raw < 64]) > len(kept)
    for s in set(kept.tolist()):
        assert np.flatnonzero(slots == s)[0] == np.flatnonzero(raw == s)[-1]
    rows = jnp.arange(1.0, k + 1.0)[:, None]
    written = np.asarray(replay.insert_reservoir(jax.random.PRNGKey(0), full, rows).data[:, 0])
    for s in range(64):
        hits = np.flatnonzero(raw == s)
        assert written[s] == (hits[-1] + 1.0 if len(hits) else 0.0)


def test_agpo_ablation_switches(demos):
    from agpo_jax.bonuses.agpo import make_detector, score_standardized
    base = dict(n_trees=25, buffer_size=1024, buffer_insert=64)
    batch = random_batch(jax.random.PRNGKey(3), (64,))
    state_only = make_agpo_bonus(TrainConfig(demo_inputs="state", **base), demos.pairs(), OBS)
    state = state_only.init(jax.random.PRNGKey(0))
    # A_d reads s alone: the action cannot change the bonus.
    b1 = state_only.compute(state, batch.obs, batch.action, batch.next_obs)
    b2 = state_only.compute(state, batch.obs, -batch.action, batch.next_obs)
    np.testing.assert_array_equal(np.asarray(b1), np.asarray(b2))
    assert float(jnp.std(b1)) > 0.01
    # Refits counted in env steps: 10,240 steps an update (the maze's), every 25,000 steps.
    config = TrainConfig(refit_every_steps=25_000, num_envs=64, batch_size=64,
                         num_minibatches=8, unroll_length=20, **base)
    bonus = make_agpo_bonus(config, demos.pairs(), OBS)
    state = bonus.init(jax.random.PRNGKey(0))
    update = jax.jit(bonus.update)
    refits = []
    for i in range(8):
        state, metrics = update(jax.random.PRNGKey(i), state, random_batch(jax.random.PRNGKey(i)),
                                jnp.int32(i), config.hparams())
        refits.append(int(metrics["detector/refits"]))
    assert refits == [0, 0, 1, 1, 2, 2, 2, 3]  # updates 2, 4, 7 end past 25k, 50k, 75k steps
    # An update at Playground's DM Control settings (983,040 steps, the cartpole ablations'
    # preset) crosses a multiple of 250,000 every time, so that cadence is refit_every=1's
    # schedule there (the ablation page relies on it).
    from agpo_jax.bonuses.agpo import refit_due
    shape = dict(num_envs=2048, batch_size=1024, unroll_length=30, num_minibatches=32)
    schedules = [[bool(refit_due(TrainConfig(**shape, **cadence), u)) for u in range(200)]
                 for cadence in (dict(refit_every_steps=250_000), dict(refit_every=1), {})]
    assert schedules[0] == schedules[1] == [True] * 200
    assert sum(schedules[2]) == 40 and schedules[2][:5] == [False] * 4 + [True]  # every 5th
    # The same cadence in steps at the maze's 10,240-step updates: the schedule the metrics
    # count above, now without a compile.
    maze = TrainConfig(refit_every_steps=25_000, num_envs=64, batch_size=64, num_minibatches=8,
                       unroll_length=20)
    assert [u for u in range(8) if refit_due(maze, u)] == [2, 4, 7]
    # Algorithm 1, line 7: the warm-up rows leave D_q after its first fit.
    emptied = make_agpo_bonus(TrainConfig(keep_warmup_rows=False, **base), demos.pairs(), OBS)
    state = emptied.warmup(jax.random.PRNGKey(1), emptied.init(jax.random.PRNGKey(0)),
                           random_batch(jax.random.PRNGKey(2)))
    assert int(state.buffer.count) == 0 and int(state.refits) == 1


def test_discriminator_and_predictor_train_alongside_every_minibatch():
    """By default one Adam step per PPO minibatch step, on a quarter of a minibatch."""
    config = TrainConfig(update_epochs=4, num_minibatches=8, batch_size=64, unroll_length=20)
    assert config.auxiliary_steps == (32, 320, 32, 320)
    explicit = config.replace(disc_steps=5, rnd_batch=256)
    assert explicit.auxiliary_steps == (5, 320, 32, 256)
    with pytest.raises(ValueError, match="config field 'rnd_steps': must be a non-negative"):
        TrainConfig(rnd_steps=-1)


def test_rnd_trains_a_second_value_head_with_its_chosen_coefficients():
    from agpo_jax import cli, envs
    from agpo_jax.methods import build
    args = cli.build_parser().parse_args(["--method", "rnd"])
    config = cli.resolve_config(args)[0]
    assert (config.bonus_scale, config.rnd.extrinsic_scale) == (0.1, 2.0)  # agpo_ablations.md
    assert cli.resolve_config(cli.build_parser().parse_args(
        ["--method", "rnd", "--bonus-scale", "0.3"]))[0].bonus_scale == 0.3
    config = config.replace(env="probe_constant", num_envs=8, batch_size=8, num_minibatches=2,
                            unroll_length=5, update_epochs=2, total_steps=800, num_evals=2,
                            num_eval_envs=2, policy_hidden=(8,), value_hidden=(8,))
    trainer = build(config, env=envs.make("probe_constant"))
    state, metrics = jax.jit(trainer.train)(jax.random.PRNGKey(0), config.hparams())
    kernel = jax.tree.leaves(state.params["value"])[-1]
    assert kernel.shape[-1] == 2  # the extrinsic and the intrinsic value
    assert np.isfinite(np.asarray(metrics["train/value_loss"])).all()
    single = build(config.replace(rnd_value_head=False), env=envs.make("probe_constant"))
    state1, _ = jax.jit(single.train)(jax.random.PRNGKey(0), config.hparams())
    assert jax.tree.leaves(state1.params["value"])[-1].shape[-1] == 1


def test_rnd_return_normaliser_follows_a_traced_discount():
    # A vmapped sweep of the discount must reach RND's running std of the intrinsic
    # return, not only the value head: the discount is read from the traced HParams.
    config = TrainConfig(method="rnd", rnd_steps=1, rnd_batch=16)
    bonus = make_rnd_bonus(config, OBS, num_envs=8)
    state = bonus.init(jax.random.PRNGKey(0))
    batch = random_batch(jax.random.PRNGKey(1), (4, 5, 8))
    sweep = jax.tree.map(lambda *x: jnp.stack(x), config.hparams(),
                         config.replace(intrinsic_discounting=0.5).hparams())
    states, _ = jax.vmap(bonus.update, in_axes=(None, None, None, None, 0))(
        jax.random.PRNGKey(2), state, batch, jnp.int32(0), sweep)
    var = np.asarray(states.return_stats.var)
    assert var[0, 0] > 2 * var[1, 0] > 0  # gamma 0.99 sums more of the raw bonus than 0.5
    alone, _ = bonus.update(jax.random.PRNGKey(2), state, batch, jnp.int32(0),
                            config.replace(intrinsic_discounting=0.5).hparams())
    np.testing.assert_allclose(np.asarray(alone.return_stats.var), var[1], rtol=1e-6)


@pytest.mark.parametrize("detector", ["iforest", "ocsvm"])
def test_agpo_detectors_saved_and_loaded_score_as_before(demos, detector, tmp_path):
    """A run's final A_d and A_q (every program's) come back from their file and score the
    same factors; a file of another detector is refused."""
    from agpo_jax.bonuses import agpo
    config = TrainConfig(detector=detector, n_trees=10, ocsvm_samples=128, buffer_size=512,
                         buffer_insert=64)
    bonus = make_agpo_bonus(config, demos.pairs(), OBS)
    keys = jax.random.split(jax.random.PRNGKey(0), 2)  # two programs, as fig5 vmaps them
    state = jax.vmap(bonus.init)(keys)
    batch = jax.tree.map(lambda x: jnp.stack([x, x + 0.5]), random_batch(jax.random.PRNGKey(2)))
    state = jax.vmap(bonus.warmup)(keys, state, batch)
    agpo.save_detectors(str(tmp_path / "d.npz"), state)
    loaded = agpo.load_detectors(str(tmp_path / "d.npz"), config, demos.pairs(), OBS)
    scores = agpo.make_factor_scores(config, demos.pairs(), OBS)
    probe = random_batch(jax.random.PRNGKey(3), (32,))
    for k in range(2):
        pick = lambda tree: jax.tree.map(lambda x: x[k], tree)
        before = scores(pick(state), probe.obs, probe.action, probe.next_obs)
        after = scores(pick(loaded), probe.obs, probe.action, probe.next_obs)
        for b, a in zip(before, after):
            np.testing.assert_array_equal(np.asarray(b), np.asarray(a))
        b = bonus.compute(pick(state), probe.obs, probe.action, probe.next_obs)
        np.testing.assert_allclose(np.asarray(before[0] * before[1]), np.asarray(b), rtol=1e-6)
    # the two programs' A_q were fitted on different states, so they score apart
    a_q = [np.asarray(scores(jax.tree.map(lambda x: x[k], loaded), probe.obs, probe.action,
                             probe.next_obs)[0]) for k in range(2)]
    assert not np.allclose(a_q[0], a_q[1])
    other = TrainConfig(detector="ocsvm" if detector == "iforest" else "iforest", n_trees=10,
                        ocsvm_samples=128, buffer_size=512, buffer_insert=64)
    with pytest.raises(ValueError, match="other detectors"):
        agpo.load_detectors(str(tmp_path / "d.npz"), other, demos.pairs(), OBS)
