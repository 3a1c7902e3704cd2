import glob
import os

import numpy as np
import pytest

from agpo_jax import demos as demo_lib
from agpo_jax.demos import DemoError, maze as maze_demos


@pytest.fixture(scope="module")
def pool():
    return demo_lib.shipped_pool("maze", 2, 2)


def test_every_shipped_pool_loads_with_four_ordered_sources():
    paths = glob.glob(os.path.join(demo_lib.DATA_DIR, "*_pool.npz"))
    assert paths
    for path in paths:
        data = demo_lib.load(path)
        returns = data.source_returns()
        assert data.num_sources == 4
        assert np.all(np.diff(returns) < 0), (path, returns)  # Source 1 best, strictly ordered


def test_maze_sources_are_clearly_ordered_and_match_header(pool):
    returns = pool.source_returns()
    assert returns[0] > returns[1] + 0.3 and returns[1] > returns[2] + 0.3
    assert returns[2] > returns[3] + 3.0
    recorded = [s["mean_return"] for s in pool.header["sources"]]
    np.testing.assert_allclose(returns, recorded, rtol=1e-5)


def test_every_shipped_pool_matches_its_env_and_gives_the_table2_set():
    from test_envs import EXPECTED_SIZES  # the env sizes that test_envs checks against the envs

    from agpo_jax.config import TrainConfig
    shipped = {os.path.basename(p)[: -len("_pool.npz")]
               for p in glob.glob(os.path.join(demo_lib.DATA_DIR, "*_pool.npz"))}
    for env_name, size in dict(EXPECTED_SIZES, maze=(2, 2)).items():
        task = demo_lib.pool_name(env_name)  # a sparse env learns from its dense task's pool
        if task not in shipped:
            continue
        chosen = demo_lib.resolve_demos(TrainConfig(env=env_name), *size)
        counts = chosen.source_counts()
        np.testing.assert_array_equal(counts, demo_lib.DEFAULT_MIX[task], err_msg=env_name)
        if tuple(demo_lib.DEFAULT_MIX[task]) == (5, 5, 5, 5):
            assert counts[0] * 4 == counts.sum()  # 1/4 of the trajectories from Source 1
        assert chosen.mean_return() < chosen.source_returns()[0]


def test_demo_mix_gives_the_counts_it_promises(pool):
    mixed = demo_lib.mix(pool, [2, 0, 3, 1])
    np.testing.assert_array_equal(mixed.source_counts(), [2, 0, 3, 1])
    assert mixed.num_trajectories == 6
    assert set(np.unique(mixed.trajectory)) == set(range(6))
    with pytest.raises(DemoError, match="asks for 99 trajectories of source 1"):
        demo_lib.mix(pool, [99, 0, 0, 0])
    with pytest.raises(DemoError, match="give a count for every source"):
        demo_lib.mix(pool, [5])


def test_transitions_pair_each_step_with_the_next_of_its_own_trajectory(pool):
    mixed = demo_lib.mix(pool, [1, 0, 2, 0])
    obs, action, next_obs, source = mixed.transitions()
    lengths = np.bincount(mixed.trajectory)
    assert obs.shape[0] == mixed.num_pairs - mixed.num_trajectories == (lengths - 1).sum()
    start = 0
    for t, length in enumerate(lengths):  # the trajectories lie in order, one after another
        assert np.all(mixed.trajectory[start:start + length] == t)
        rows = slice(start - t, start - t + length - 1)
        np.testing.assert_array_equal(obs[rows], mixed.obs[start:start + length - 1])
        np.testing.assert_array_equal(next_obs[rows], mixed.obs[start + 1:start + length])
        np.testing.assert_array_equal(action[rows], mixed.action[start:start + length - 1])
        assert np.all(source[rows] == mixed.source[start])
        start += length


def test_scripted_pool_is_reproducible():
    a = maze_demos.make_pool(per_source=2, seed=3)
    b = maze_demos.make_pool(per_source=2, seed=3)
    np.testing.assert_array_equal(a.obs, b.obs)


def test_save_load_round_trip(tmp_path, pool):
    path = str(tmp_path / "demos.npz")
    demo_lib.save(path, pool)
    again = demo_lib.load(path, 2, 2)
    np.testing.assert_array_equal(again.obs, pool.obs)
    assert again.header["env"] == "maze" and again.header["version"] == 1


def _write(path, **arrays):
    np.savez(path, **arrays)
    return str(path)


def test_bad_demo_files_are_named(tmp_path, pool):
    good = dict(obs=pool.obs[:10], action=pool.action[:10], trajectory=np.zeros(10, int),
                source=np.zeros(10, int), returns=np.zeros(1), header=np.array("{}"))
    cases = {
        "missing": (dict(obs=good["obs"]), "missing key(s) action"),
        "dims": (dict(good, obs=np.zeros((10, 5))), "observations have 5 dimensions but the env expects 2"),
        "nan": (dict(good, obs=np.where(np.arange(10)[:, None] == 4, np.nan, good["obs"])),
                "contain NaN or inf (first at row 4)"),
        "empty": (dict(good, obs=np.zeros((0, 2)), action=np.zeros((0, 2)),
                       trajectory=np.zeros(0, int), source=np.zeros(0, int)), "empty"),
        "actions": (dict(good, action=good["action"] * 5), "actions must lie in [-1, 1]"),
    }
    for name, (arrays, message) in cases.items():
        path = _write(tmp_path / f"{name}.npz", **arrays)
        with pytest.raises(DemoError) as info:
            demo_lib.load(path, 2, 2)
        assert path in str(info.value) and message in str(info.value), (name, str(info.value))
    with pytest.raises(DemoError, match="no such demonstration file"):
        demo_lib.load(str(tmp_path / "absent.npz"))
    (tmp_path / "junk.npz").write_text("not a zip")
    with pytest.raises(DemoError, match="not an .npz archive"):
        demo_lib.load(str(tmp_path / "junk.npz"))


def test_table3_presets_raise_source1_share_and_mean_return(pool):
    means, shares = [], []
    for name in ("demo1", "demo2", "demo3", "demo4", "demo5"):
        counts = demo_lib.parse_mix(name)
        assert sum(counts) == 20  # the same number of trajectories in every set
        chosen = demo_lib.mix(pool, counts)
        np.testing.assert_array_equal(np.bincount(chosen.trajectory_sources(), minlength=4), counts)
        means.append(chosen.mean_return())
        shares.append(counts[0] / 20)
    assert shares[0] == 0.25 and shares[-1] == 1.0
    assert np.all(np.diff(means) > 0), means  # rising average return, as in Table 3
    with pytest.raises(DemoError, match="neither trajectory counts"):
        demo_lib.parse_mix("demo9")


def test_shipped_source_policies_reproduce_their_pools_actions():
    """Each MuJoCo / DM Control pool ships with its source policies (demos/policies.py), and
    a reloaded source gives, on the pool's own observations, the actions it recorded."""
    from agpo_jax.demos import policies
    for path in glob.glob(os.path.join(demo_lib.DATA_DIR, "*_pool.npz")):
        task = os.path.basename(path)[: -len("_pool.npz")]
        if task == "maze":  # scripted demonstrators, no policy file
            continue
        data = demo_lib.load(path)
        sources = demo_lib.sources_path(task)
        assert os.path.exists(sources), f"{path} ships without {sources}"
        # A pool recorded on a GPU ran its float32 matmuls in TF32 (jax's default there), so
        # its actions match a CPU replay to about 1e-2 (HalfCheetah's: 6.6e-3 at most), not 1e-4.
        atol = 1e-4 if data.header.get("device", "cpu") == "cpu" else 2e-2
        for k in range(data.num_sources):
            policy = policies.load_policy(sources, k)
            rows = np.flatnonzero(data.source == k)[:2000]
            np.testing.assert_allclose(np.asarray(policy.act(data.obs[rows])), data.action[rows],
                                       atol=atol)


def test_collector_rolls_out_in_full_float32():
    # On a GPU jax's default float32 matmul is TF32; pools and reload checks must not be.
    import jax
    import jax.numpy as jnp

    from agpo_jax import envs
    from agpo_jax.demos import collect
    env = envs.make("maze")
    run = collect.make_collector(env, lambda w, obs: jnp.tanh(obs @ w), 2, 5)
    text = str(jax.make_jaxpr(run)(jnp.ones((env.observation_size, env.action_size)),
                                   jax.random.PRNGKey(0)))
    assert "dot_general" in text and "Precision.HIGHEST" in text


def test_a_sparse_task_takes_its_own_pool_where_one_ships(tmp_path, monkeypatch):
    assert demo_lib.pool_name("cartpole_swingup_sparse", lambda name: False) == "cartpole_swingup"
    assert demo_lib.pool_name("walker2d_sparse", lambda name: False) == "walker2d"
    own = lambda name: name == "cartpole_swingup_sparse"
    assert demo_lib.pool_name("cartpole_swingup_sparse", own) == "cartpole_swingup_sparse"
    monkeypatch.setattr(demo_lib, "DATA_DIR", str(tmp_path))
    assert demo_lib.pool_path("cartpole_swingup_sparse").endswith("cartpole_swingup_pool.npz")
    (tmp_path / "cartpole_swingup_sparse_pool.npz").write_bytes(b"")
    assert demo_lib.pool_path("cartpole_swingup_sparse") == str(
        tmp_path / "cartpole_swingup_sparse_pool.npz")
    assert demo_lib.default_mix("cartpole_swingup_sparse") == (5, 5, 5, 5)


def test_the_shipped_sparse_cartpole_pool_holds_sparse_returns():
    # Table 1 lists Cartpole.Swingup_Sparse's sources by the sparse return: a count of the
    # steps that pay 1, where the dense task's returns are fractional.
    pool = demo_lib.shipped_pool("cartpole_swingup_sparse")
    assert demo_lib.pool_name("cartpole_swingup_sparse") == "cartpole_swingup_sparse"
    assert pool.header["env"] == "cartpole_swingup_sparse"
    assert np.array_equal(pool.returns, np.round(pool.returns))
    means = [s["mean_return"] for s in pool.header["sources"]]
    assert means == sorted(means, reverse=True)
    dense = demo_lib.shipped_pool("cartpole_swingup")
    assert not np.array_equal(dense.returns, np.round(dense.returns))
