"""The experiment scripts run in tiny configurations on CPU, so that they cannot rot."""

import json
import os
import shutil
import subprocess
import sys

import chex
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "experiments"))

TINY = ["--set", "num_envs=8", "--set", "batch_size=8", "--set", "num_minibatches=2",
        "--set", "unroll_length=5", "--set", "update_epochs=1", "--set", "num_evals=2",
        "--set", "num_eval_envs=2", "--set", "n_trees=5", "--set", "buffer_size=64",
        "--set", "buffer_insert=16", "--set", "policy_hidden=8", "--set", "value_hidden=8"]


def test_fig5_records_a_cell_then_skips_it(tmp_path, capsys):
    import fig5
    argv = ["--task", "maze", "--method", "agpo-iforest", "--seeds", "2", "--steps", "320",
            "--results", str(tmp_path)] + TINY
    record = fig5.main(argv)
    assert record["seeds"] == 2 and len(record["task_return"]) == 2
    assert len(record["task_return"][0]) == 2
    assert record["gpu_minutes"] == pytest.approx(
        (record["compile_s"] + record["train_s"]) / 60.0)
    with open(tmp_path / "maze__agpo-iforest.json") as f:
        saved = json.load(f)
    assert saved["config"]["detector"] == "iforest"
    # The pool it learned from, by content: results of another pool can be told apart.
    import hashlib
    from agpo_jax.demos import pool_path
    with open(pool_path("maze"), "rb") as f:
        assert saved["demos"] == {"file": "agpo_jax/data/maze_pool.npz",
                                  "sha256": hashlib.sha256(f.read()).hexdigest()}
    assert fig5.main(argv) is None and "already recorded" in capsys.readouterr().out
    # The default progress folder went with the finished cell, empty parents too.
    assert not os.path.exists(os.path.dirname(fig5.progress_folder(str(tmp_path / "x.json"))))
    # Every program's final detectors are kept, and final_bonus.py scores each program's
    # policy with its own (its regions are cartpole's; on the maze only the wiring is read).
    assert saved["detectors"] == "maze__agpo-iforest_detectors.npz"
    sys.path.insert(0, os.path.join(ROOT, "experiments", "analysis"))
    import final_bonus
    result = final_bonus.measure(str(tmp_path / "maze__agpo-iforest.json"), 2, 0)
    assert [r["program"] for r in result["programs"]] == [1, 2]
    for regions in [r["regions"] for r in result["programs"]] + [result["pooled"]]:
        assert sum(r["share"] for r in regions.values()) == pytest.approx(1.0)
        for r in regions.values():
            assert all(0.0 <= r[f] <= 1.0 for f in final_bonus.FACTORS if r[f] == r[f])
    with pytest.raises(SystemExit):
        final_bonus.main([str(tmp_path / "maze__agpo-iforest.json")])
    assert "this reads cartpole only" in capsys.readouterr().err


@pytest.mark.slow
def test_bench_train_tiny_runs(tmp_path):
    out = tmp_path / "bench.md"
    proc = subprocess.run([sys.executable, os.path.join(ROOT, "experiments", "bench_train.py"),
                           "--tiny", "--rows", "raw,agpo_if_5,pieces_agpo_if,eval_batch",
                           "--out", str(out)],
                          capture_output=True, text=True, timeout=900, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-2000:]
    table = out.read_text()
    for row in ("raw", "agpo_if_5", "pieces_agpo_if", "eval_batch"):  # ppo_5: agpo_if_5's code
        assert f"| {row} |" in table
    assert "batched" in table  # the eval_batch row's note
    assert "failed" not in table
    assert "ms per update: rollout" in table
    with open(tmp_path / "bench.json") as f:  # the record carries where it came from
        record = json.load(f)
    assert {"device", "date", "commit", "command", "env", "steps", "settings"} <= set(record)
    assert record["command"].startswith("python experiments/bench_train.py --tiny")


def test_bench_train_row_cut_off_keeps_where_it_was():
    """A row cut off by --row-timeout keeps the stage lines it printed before the cut, so
    that where the time went can be told."""
    import bench_train

    child = [sys.executable, "-c", "import sys, time; print('[t] trainer built', file=sys.stderr, "
             "flush=True); print('partial', flush=True); time.sleep(60)"]
    stdout, stderr, failed = bench_train.run_child(child, 3)
    assert failed
    assert "partial" in stdout
    assert [l for l in stderr.splitlines() if l] == ["[t] trainer built", "timed out after 3 s"]
    stdout, stderr, failed = bench_train.run_child([sys.executable, "-c", "print('RESULT {}')"], 30)
    assert (stdout.strip(), failed) == ("RESULT {}", False)


def test_bench_detectors_tiny_runs(tmp_path):
    out = tmp_path / "det.md"
    proc = subprocess.run([sys.executable, os.path.join(ROOT, "experiments", "bench_detectors.py"),
                           "--sizes", "500", "--trees", "5", "--svm-samples", "64", "--out", str(out)],
                          capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "| iforest | 500 |" in out.read_text()


def test_make_demos_tiny_writes_a_pool_whose_sources_reload(tmp_path):
    import make_demos
    import numpy as np

    from agpo_jax import demos as demo_lib
    from agpo_jax.demos import policies

    # Trained on the maze, scored and rolled out on maze_open (as a sparse task's pool is made
    # from its dense task's training), picked by target returns.
    summary = make_demos.main(["--tiny", "--out", str(tmp_path), "--seeds", "2",
                               "--num-evals", "4", "--check-episodes", "4",
                               "--rescore-episodes", "3", "--pool-task", "maze_open",
                               "--targets", "9.5,5,0,-3"])
    rescored = np.array(summary["rescored_returns"])
    assert rescored.shape == (4, 2)  # every snapshot (4 evals x 2 seeds) scored again
    for source, where in zip(summary["sources"], summary["chosen"]):  # ... and chosen on that
        assert source["eval_return"] == pytest.approx(rescored[where["eval_index"], where["seed"]])
    assert summary["trained_on"] == "maze" and (tmp_path / "maze_train.csv").exists()
    assert not (tmp_path / "maze_pool.npz").exists()
    means = [s["mean_return"] for s in summary["sources"]]
    assert summary["bands"] == make_demos.band_check("maze_open", [9.5, 5, 0, -3], means)
    pool = demo_lib.load(str(tmp_path / "maze_open_pool.npz"), 2, 2)
    assert pool.header["env"] == "maze_open"
    np.testing.assert_array_equal(pool.source_counts(), [3, 2, 2, 2])
    recorded = [s["mean_return"] for s in pool.header["sources"]]
    np.testing.assert_allclose(pool.source_returns(), recorded, rtol=1e-5, atol=1e-6)
    assert recorded == sorted(recorded, reverse=True)  # Source 1 is the best
    assert len(summary["reload_check"]) == 4
    # A reloaded source acts exactly as it did when its demos were recorded.
    for k in range(4):
        policy = policies.load_policy(str(tmp_path / "maze_open_sources.npz"), k)
        rows = pool.source == k
        np.testing.assert_allclose(np.asarray(policy.act(pool.obs[rows])), pool.action[rows],
                                   atol=1e-5)


def test_sources_are_picked_nearest_table1_and_checked_against_its_bands():
    import make_demos
    import numpy as np

    returns = np.array([[100.0, 1500.0], [1000.0, 2100.0], [4000.0, 5300.0]])
    chosen = make_demos.choose_for_targets(returns, make_demos.TABLE1["halfcheetah"])
    assert chosen == [(2, 1), (1, 1), (0, 1), (1, 0)]  # 5300, 2100, 1500, 1000: paper's order
    bands = make_demos.band_check("halfcheetah", [5472, 2018], [5300.0, 2600.0])
    assert bands[0]["outside_by"] == 0.0  # within 15% of 5,472
    assert bands[1]["outside_by"] == pytest.approx(2600 - 2018 * 1.15)
    assert make_demos.band_check("reacher", [-1.8], [-2.5])[0]["outside_by"] == pytest.approx(0.2)


@pytest.mark.parametrize("argv, message", [
    (["--pool-task", "cartpole_swingup_sparse"], "--pool-task: give --rescore-episodes"),
    (["--pool-task", "nope", "--rescore-episodes", "3"], "--pool-task: unknown env 'nope'"),
    (["--match-table1"], "Table 1 has no row for maze"),
    (["--targets", "1,2,3"], "--targets 1,2,3: give four returns"),
    (["--targets", "1,2,3,4", "--match-table1"], "not both"),
    (["--also", "cell.json"], "--also: give --rescore-episodes"),
    (["--also", "no/such.json", "--rescore-episodes", "2"], "--also no/such.json: cannot be read"),
])
def test_make_demos_refuses_a_bad_choice_before_training(argv, message, tmp_path, capsys):
    import make_demos

    with pytest.raises(SystemExit) as exit_info:
        make_demos.main(["--tiny", "--out", str(tmp_path)] + argv)
    assert exit_info.value.code == 2 and message in capsys.readouterr().err
    assert not os.listdir(tmp_path)  # nothing made


def _also_cell(folder, config, returns, **changes):
    """A fig5-style PPO record of `config` (with `changes` to its recorded settings) whose
    programs are freshly initialised policies, one per return in `returns`."""
    import jax

    from agpo_jax import envs
    from agpo_jax.demos import policies
    from agpo_jax.nn import networks, normalizer

    env = envs.make(config.env)
    net = networks.make_policy_network(env.observation_size, env.action_size,
                                       config.ppo.policy_hidden)
    params = [net.init(jax.random.PRNGKey(k)) for k in range(len(returns))]
    stats = [normalizer.init(env.observation_size) for _ in returns]
    os.makedirs(folder, exist_ok=True)
    header = policies.policy_header(config.env, env, config, sources=[
        dict(name=f"program {k + 1}", seed=k, final_return=r) for k, r in enumerate(returns)])
    policies.save_policies(os.path.join(folder, "maze__ppo_policies.npz"), header, params, stats)
    record = dict(task=config.env, method="ppo", config={**config.flat(), **changes},
                  policies="maze__ppo_policies.npz", steps=[12_345],
                  task_return=[list(returns)], commit="abc1234", command="python experiments/fig5.py")
    path = os.path.join(folder, "maze__ppo.json")
    with open(path, "w") as f:
        json.dump(record, f, default=list)
    return path


def _tiny_config(tmp_path):
    import make_demos

    parser = make_demos._parser()
    return make_demos._config(parser.parse_args(["--tiny", "--out", str(tmp_path)]), parser)[2]


def test_another_cells_policies_join_the_candidates_only_at_the_same_settings(tmp_path):
    import make_demos
    import numpy as np

    config = _tiny_config(tmp_path)
    good = _also_cell(tmp_path / "good", config, [-3.0, -3.0])
    assert make_demos.also_record(good, "maze", config)["policies_file"].endswith("_policies.npz")
    other = _also_cell(tmp_path / "lr", config, [-3.0], learning_rate=1e-3)
    with pytest.raises(ValueError, match="learning_rate 0.001 against 0.0003"):
        make_demos.also_record(other, "maze", config)
    with pytest.raises(ValueError, match="not PPO on hopper"):
        make_demos.also_record(good, "hopper", config)
    # A record made before a setting existed ran at its earlier behaviour (config.ADDED).
    with open(good) as f:
        older = json.load(f)
    del older["config"]["anneal_learning_rate"]
    with open(good, "w") as f:
        json.dump(older, f)
    assert make_demos.also_record(good, "maze", config)
    annealed = _also_cell(tmp_path / "anneal", config, [-3.0], anneal_learning_rate=True)
    with pytest.raises(ValueError, match="anneal_learning_rate True against False"):
        make_demos.also_record(annealed, "maze", config)
    # The candidates' ids: this run's (eval, seed), then ("also", i), nearest first.
    returns = np.array([[0.0, 5.0], [10.0, 30.0]])
    chosen = make_demos.choose_for_targets(returns, [100.0, 29.0, 20.0, 0.0], also_returns=[90.0, 21.0])
    assert chosen == [("also", 0), (1, 1), ("also", 1), (0, 0)]


def test_make_demos_takes_sources_from_another_cell(tmp_path):
    import make_demos
    import numpy as np

    from agpo_jax import demos as demo_lib

    # Two untrained policies never reach the maze's goal: -3, the return of a miss, as
    # every snapshot of a run too short to learn; on a tie the other cell's come first.
    record = _also_cell(tmp_path / "cell", _tiny_config(tmp_path), [-3.0, -3.0])
    summary = make_demos.main(["--tiny", "--out", str(tmp_path / "out"), "--seeds", "1",
                               "--num-evals", "2", "--check-episodes", "2",
                               "--rescore-episodes", "2", "--targets=-3,-3,-3,-3",
                               "--also", record])
    np.testing.assert_allclose(summary["also_rescored_returns"], [-3.0, -3.0], atol=1e-4)
    assert summary["also"] == [dict(record=record, commit="abc1234",
                                    command="python experiments/fig5.py")]
    assert sorted(c["program"] for c in summary["chosen"] if "record" in c) == [0, 1]
    pool = demo_lib.load(str(tmp_path / "out" / "maze_pool.npz"), 2, 2)
    named = [s for s in pool.header["sources"] if "from" in s]
    assert len(named) == 2 and all(s["from"]["record"] == record for s in named)
    assert all(s["env_steps"] == 12_345 and record in s["name"] for s in named)
    np.testing.assert_array_equal(pool.source_counts(), [3, 2, 2, 2])


def test_choose_sources_spreads_the_four_qualities():
    import make_demos
    import numpy as np

    returns = np.array([[0.0, 5.0], [10.0, 30.0], [50.0, 70.0], [90.0, 100.0]])
    chosen = make_demos.choose_sources(returns)
    picked = [returns[e, s] for e, s in chosen]
    assert picked[0] == 100.0 and len(set(chosen)) == 4
    assert picked == [100.0, 50.0, 30.0, 10.0]  # nearest to 45%, 30%, 15% of the range


def test_fig3_maze_score_ranks_trajectories_by_quality(tmp_path):
    import bonus_analysis
    record = bonus_analysis.main(["fig3", "--per-source", "5", "--trees", "50",
                                  "--out", str(tmp_path / "fig3")])
    assert record["spearman_return_vs_mean_score"] > 0.5  # the paper's Fig. 3 claim
    from PIL import Image
    with Image.open(tmp_path / "fig3.png") as image:  # written with a 256-colour palette
        assert image.mode == "P" and image.size[0] > 1000


def test_fig4_on_the_maze_reweighting_moves_the_bonus_towards_quality(tmp_path):
    import bonus_analysis
    record = bonus_analysis.main(["fig4", "--task", "maze", "--out", str(tmp_path / "fig4")])
    # Low-quality pairs dominate the demos, so 1 - A_d favours them; A_q's re-weighting
    # moves B towards quality (Section 5.2).
    assert record["spearman_return_vs_mean_1_minus_Ad"] < 0
    assert record["spearman_return_vs_mean_bonus"] > record["spearman_return_vs_mean_1_minus_Ad"]


def test_spearman_matches_scipy():
    import bonus_analysis
    import numpy as np
    from scipy.stats import spearmanr
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=30), rng.normal(size=30)
    a[:5] = 1.0  # ties
    assert abs(bonus_analysis.spearman(a, b) - spearmanr(a, b).statistic) < 1e-12


@pytest.mark.slow
def test_fig5_beta_sweep_and_demo_mix_cells(tmp_path):
    import fig5
    results = tmp_path / "fig5"
    base = ["--task", "maze", "--method", "agpo-iforest", "--seeds", "2", "--steps", "320",
            "--results", str(results), "--progress", str(tmp_path / "progress")] + TINY
    record = fig5.main(base + ["--beta-sweep", "0,0.5"])
    assert record["beta"] == [0.0, 0.0, 0.5, 0.5] and len(record["task_return"][0]) == 4  # [evals][programs]
    assert set(record["final_by_beta"]) == {"0.0", "0.5"}
    assert (tmp_path / "beta" / "maze__agpo-iforest.json").exists()
    # Every program's final policy is kept beside the record, each its own.
    import numpy as np

    from agpo_jax.demos import policies
    kept = str(tmp_path / "beta" / record["policies"])
    programs = [policies.load_policy(kept, k) for k in range(4)]
    assert [(p.info["seed"], p.info["beta"]) for p in programs] == [(0, 0), (1, 0), (0, 0.5), (1, 0.5)]
    assert [p.info["final_return"] for p in programs] == record["task_return"][-1]
    obs = np.linspace(-1, 1, 8, dtype=np.float32).reshape(4, 2)
    actions = [np.asarray(p.act(obs)) for p in programs]
    assert actions[0].shape == (4, 2)
    assert all(not np.allclose(actions[0], a) for a in actions[1:])  # not one lane four times
    record = fig5.main(base + ["--demo-mix", "demo3"])
    assert record["config"]["demo_mix"] == "demo3"
    assert (tmp_path / "table3" / "maze__agpo-iforest__demo3.json").exists()
    # Fig. 7: the maze's default set is Table 3's Demo 1, so its Fig. 5 cell is that column.
    results.mkdir()
    with open(results / "maze__agpo-iforest.json", "w") as f:
        json.dump(dict(final_mean=1.5, final_std=0.5, seeds=2, steps=[160, 320],
                       task_return=[[1.0, 0.0], [2.0, 1.0]]), f)
    points = fig5.table3_points("maze", str(results))
    assert list(points) == ["agpo-iforest"]
    assert [p[0] for p in points["agpo-iforest"]] == ["demo1", "demo3"]
    assert points["agpo-iforest"][0][1:] == (1.5, 0.5, 2)
    assert points["agpo-iforest"][1][1] == record["final_mean"]
    # Demo 5 (Source 1 only) draws better demos than Demo 1 (a quarter from Source 1).
    assert fig5.demo_set_return("maze", "demo5") > fig5.demo_set_return("maze", "demo1")
    assert fig5.main(["--plot", "--results", str(results)]) is None
    for png in ("fig5/maze.png", "table3/maze.png", "beta/maze__agpo-iforest.png"):
        assert (tmp_path / png).stat().st_size > 0, png


def test_make_demos_resumes_training_across_calls(tmp_path):
    import make_demos
    from agpo_jax import checkpoint
    argv = ["--tiny", "--out", str(tmp_path), "--seeds", "2", "--num-evals", "4",
            "--check-episodes", "2", "--train-only", "--eval-batch", "1"]
    # A budget that ends training after the first eval: the call stops, keeping its progress.
    assert make_demos.main(argv + ["--time-budget", "1e-3"]) is None
    assert checkpoint.latest_step(str(tmp_path / "maze_progress")) == 1
    summary = make_demos.main(argv)
    assert summary["resumed"] and summary["training_complete"]
    # Each call's card is kept with the evals it ran, not only the last call's.
    assert [c["evals"] for c in summary["training_calls"]] == [[0, 1], [1, 4]]
    assert all(c["device"] and c["commit"] for c in summary["training_calls"])
    with open(tmp_path / "maze_train.csv") as f:
        steps = [int(line.split(",")[0]) for line in f.read().splitlines()[1:]]
    assert len(steps) == 4 and steps == sorted(steps) and len(set(steps)) == 4


def test_make_demos_batched_evals_give_the_curve_of_one_eval_per_chunk(tmp_path):
    import make_demos
    import numpy as np
    curves = {}
    for group in ("1", "2"):
        out = tmp_path / group
        summary = make_demos.main(["--tiny", "--out", str(out), "--seeds", "2", "--num-evals", "4",
                                   "--check-episodes", "2", "--eval-batch", group])
        assert summary["training_complete"]
        with open(out / "maze_train.csv") as f:
            curves[group] = [[float(x) for x in line.split(",")[2:]]
                             for line in f.read().splitlines()[1:]]
    assert len(curves["1"]) == 4
    np.testing.assert_allclose(curves["1"], curves["2"], atol=1e-3)  # the CSV keeps 3 decimals
    with pytest.raises(SystemExit):
        make_demos.main(["--tiny", "--out", str(tmp_path / "bad"), "--eval-batch", "3",
                         "--num-evals", "2"])


def _register_overflowing_task(name):
    """From step 12 on the reward is 1e30, so the first update that sees it overflows its
    value loss (the non-finite guard's case)."""
    import jax.numpy as jnp
    from agpo_jax import envs

    class Overflow(envs.Env):
        observation_size, action_size, episode_length = 1, 1, 40

        def reset(self, key):
            zero = jnp.zeros(())
            return envs.State(physics=jnp.zeros((), jnp.int32), obs=jnp.zeros(1), reward=zero,
                              done=zero, metrics={"task_reward": zero})

        def step(self, state, action):
            t = state.physics + 1
            reward = jnp.where(t >= 12, 1e30, -jnp.sum(action ** 2))
            return state.replace(physics=t, obs=t / 40.0 * jnp.ones(1), reward=reward,
                                 metrics={"task_reward": reward})

    envs.register(name, lambda **kw: Overflow())


def test_a_fig5_cell_the_guard_stops_is_recorded_as_diverged_and_then_skipped(
        tmp_path, capsys, monkeypatch):
    import fig5
    _register_overflowing_task("test_fig5_overflow")
    overrides = dict(num_envs=4, batch_size=4, num_minibatches=1, unroll_length=4,
                     update_epochs=1, num_evals=6, num_eval_envs=2, policy_hidden=(4,),
                     value_hidden=(4,))
    progress = tmp_path / "cell"
    with pytest.raises(SystemExit) as stop:
        fig5.run_cell("test_fig5_overflow", "ppo", 2, 96, overrides, str(tmp_path),
                      progress_dir=str(progress), eval_batch=1)
    path = tmp_path / "test_fig5_overflow__ppo.diverged.json"
    assert str(stop.value) == ("error: non-finite value loss at update 1 of seed 0; the run "
                               f"stopped with the state before it (during eval 2); recorded in {path}")
    record = json.loads(path.read_text())
    assert record["diverged"].startswith("non-finite value loss at update 1")
    assert len(record["steps"]) == 1 and len(record["task_return"][0]) == 2  # eval 1, 2 seeds
    assert record["config"]["num_envs"] == 4 and record["commit"] and record["device"]
    assert not (tmp_path / "test_fig5_overflow__ppo.json").exists()
    assert os.listdir(progress)  # eval 1's checkpoint stays: nothing is lost
    monkeypatch.setattr(fig5, "TASKS", fig5.TASKS + ("test_fig5_overflow",))
    capsys.readouterr()
    assert fig5.main(["--task", "test_fig5_overflow", "--method", "ppo",
                      "--results", str(tmp_path)]) is None
    assert "records that this cell diverged; skipping" in capsys.readouterr().out
    fig5.main(["--list", "--results", str(tmp_path)])
    assert "done: ppo (diverged)" in capsys.readouterr().out


def test_fig5_cell_resumes_across_calls(tmp_path):
    import fig5
    argv = ["--task", "maze", "--method", "ppo", "--seeds", "2", "--steps", "640",
            "--results", str(tmp_path / "fig5"), "--progress", str(tmp_path / "cell")] + TINY
    argv += ["--set", "num_evals=3", "--eval-batch", "1"]
    from agpo_jax import checkpoint
    # A budget that ends the call after its first eval: no record yet, the progress kept.
    assert fig5.main(argv + ["--time-budget", "1e-3"]) is None
    assert checkpoint.latest_step(str(tmp_path / "cell")) == 1
    assert not (tmp_path / "fig5" / "maze__ppo.json").exists()
    record = fig5.main(argv)
    assert record["device_calls"] == 2 and len(record["steps"]) == 3
    # each call's card is kept, so a cell resumed on another card says so
    assert record["devices"] == [fig5.device_kind()] * 2 and record["device"] == fig5.device_kind()
    assert record["steps"] == sorted(set(record["steps"]))
    assert not (tmp_path / "cell").exists()  # the finished cell leaves no progress behind


def test_an_agpo_cell_keeps_its_detectors_after_each_call(tmp_path):
    import fig5
    import numpy as np
    argv = ["--task", "maze", "--method", "agpo-iforest", "--seeds", "1", "--steps", "640",
            "--results", str(tmp_path), "--progress", "none", "--eval-batch", "1",
            "--detectors-every-call"] + TINY + ["--set", "refit_every=1"]
    record = fig5.main(argv)
    assert [e for e, _ in record["detector_snapshots"]] == [1, 2]
    saved = [np.load(tmp_path / name) for _, name in record["detector_snapshots"]]
    final = np.load(tmp_path / record["detectors"])
    quality = [k for k in final.files if "quality" in k]
    # A_q is refitted between the evals, so the two snapshots differ; the last is the final one.
    assert any(not np.array_equal(saved[0][k], saved[1][k]) for k in quality)
    assert all(np.array_equal(saved[1][k], final[k]) for k in final.files)
    assert record["detector_snapshots"][-1][1] == record["detectors"]  # not saved twice
    assert sorted(p.name for p in tmp_path.glob("*_detectors*.npz")) == [
        "maze__agpo-iforest_detectors.npz", "maze__agpo-iforest_detectors_eval1.npz"]
    with pytest.raises(SystemExit):
        fig5.main(["--task", "maze", "--method", "ppo", "--detectors-every-call",
                   "--results", str(tmp_path / "ppo")])
    # The analysis scores each snapshot's detectors along one coordinate of a state.
    sys.path.insert(0, os.path.join(ROOT, "experiments", "analysis"))
    import bonus_over_training
    xs = (-0.3, 0.0, 0.05, 0.3)
    result = bonus_over_training.measure(str(tmp_path / "maze__agpo-iforest.json"),
                                         base=np.zeros(2), index=0, values=xs)
    rows = result["snapshots"]
    assert [r["evals"] for r in rows] == [1, 2] and result["detector"] == "iforest"
    b = np.asarray(rows[1]["factors"]["B"])
    np.testing.assert_allclose(b, np.multiply(rows[1]["factors"]["A_q"], rows[1]["factors"]["1 - A_d"]),
                               atol=1e-4)
    assert b.shape == (1, 4) and rows[0]["factors"]["A_q"] != rows[1]["factors"]["A_q"]
    np.testing.assert_allclose(rows[1]["edge_minus_centre"], [b[0, [0, 3]].mean() - b[0, [1, 2]].mean()],
                               atol=1e-4)


def test_a_time_budget_leaves_a_dm_control_cell_points_to_stop_at():
    import fig5
    from agpo_jax.loop import default_batch
    config = fig5.cell_config("cartpole_swingup", "ppo", 20_000_000, {})
    assert config.eval_batch == 10 and default_batch(config, 480) == 2
    assert default_batch(config) == config.eval_batch  # no budget: the config's batch
    maze = fig5.cell_config("maze", "ppo", 2_500_000, {})
    assert default_batch(maze, 480) == maze.eval_batch == 2
    assert default_batch(maze.replace(num_evals=3), 480) == 1


def test_fig5_batched_evals_match_evaluating_after_each_chunk(tmp_path):
    """Evals run three at a time give the numbers of an eval after each chunk."""
    import jax
    import numpy as np
    import fig5
    from agpo_jax.config import parse_assignments
    from agpo_jax.methods import build

    # A probe whose eval returns move with the policy and the key.
    overrides = dict(num_envs=16, batch_size=16, num_minibatches=2, unroll_length=4,
                     update_epochs=2, num_eval_envs=8, learning_rate=3e-3, policy_hidden=(8,),
                     value_hidden=(8,), num_evals=3)
    record = fig5.run_cell("probe_target", "ppo", 2, 1536, overrides, str(tmp_path),
                           eval_batch=3)
    assert record["eval_batch"] == 3 and len(record["task_return"]) == 3
    assert len({round(r, 5) for r in np.ravel(record["task_return"])}) == 6
    config = fig5.cell_config("probe_target", "ppo", 1536, overrides)
    trainer = build(config)
    hparams = config.hparams()
    state = jax.jit(jax.vmap(trainer.init, in_axes=(0, None)))(
        jax.random.split(jax.random.PRNGKey(config.seed), 2), hparams)
    chunk = jax.jit(jax.vmap(trainer.step, in_axes=(0, None)))
    for i in range(3):
        state, metrics, _ = chunk(state, hparams)
        metrics = jax.tree.map(lambda x: x[:, 0], metrics)
        assert record["steps"][i] == int(metrics["env_steps"][0])
        np.testing.assert_allclose(record["task_return"][i], metrics["eval/task_return"],
                                   rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(record["episode_return"][i], metrics["eval/episode_return"],
                                   rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match="eval batch 4: give a divisor of num_evals"):
        fig5.run_cell("maze", "ppo", 1, 480, parse_assignments(TINY[1::2]), str(tmp_path),
                      eval_batch=4)


def test_checkpoints_without_env_states_keep_the_rest(tmp_path, monkeypatch):
    """agpo_jax.loop's Checkpointer as the harnesses use it: the env states left out (a
    resumed run gets fresh ones), extra arrays beside the state, the replay compacted."""
    import jax
    import numpy as np
    from agpo_jax import checkpoint, loop
    from agpo_jax.config import TrainConfig
    from agpo_jax.methods import build

    config = TrainConfig(env="maze", method="agpo", total_steps=640, num_envs=8, batch_size=8,
                         num_minibatches=2, unroll_length=5, update_epochs=1, num_evals=2,
                         num_eval_envs=2, n_trees=5, buffer_size=64, buffer_insert=16,
                         policy_hidden=(8,), value_hidden=(8,))
    trainer = build(config)
    init = jax.jit(jax.vmap(trainer.init, in_axes=(0, None)))
    state = init(jax.random.split(jax.random.PRNGKey(0), 2), config.hparams())  # replay warmed up
    fresh = init(jax.random.split(jax.random.PRNGKey(1), 2), config.hparams())
    saver = loop.Checkpointer(str(tmp_path / "p"), env_states=False)
    saver.save(1, state, {"rows": [1, 2]}, {"extra": [np.arange(3.0)]})
    restored, extras, meta = saver.restore(fresh, {"extra": [np.zeros(3)]})
    assert meta["rows"] == [1, 2]
    np.testing.assert_array_equal(extras["extra"][0], np.arange(3.0))
    for name in ("params", "opt_state", "obs_stats", "bonus_state", "key", "update_step"):
        chex.assert_trees_all_equal(getattr(restored, name), getattr(state, name), strict=True)
    chex.assert_trees_all_equal(restored.env_state, fresh.env_state)  # envs: the fresh ones
    with pytest.raises(checkpoint.CheckpointError, match="resume with the same config and seed count"):
        saver.restore(init(jax.random.split(jax.random.PRNGKey(1), 3), config.hparams()),
                      {"extra": [np.zeros(3)]})
    # compact: the bonus state's large float arrays come back rounded, the rest exact.
    monkeypatch.setattr(loop, "COMPACT_OVER", 100)
    compact = loop.Checkpointer(str(tmp_path / "c"), env_states=False, compact=True)
    compact.save(1, state, {})
    restored, _, _ = compact.restore(fresh)
    rounded = 0
    for a, b in zip(jax.tree.leaves(restored.bonus_state), jax.tree.leaves(state.bonus_state)):
        a, b = np.asarray(a), np.asarray(b)
        assert a.dtype == b.dtype
        np.testing.assert_allclose(a, b, rtol=1e-3, atol=1e-3)
        rounded += not np.array_equal(a, b)
    assert rounded > 0
    chex.assert_trees_all_equal(restored.params, state.params, strict=True)


def test_reload_check_reproduces_the_shipped_cartpole_sources(tmp_path):
    import reload_check
    record = reload_check.main(["--tasks", "cartpole_swingup", "--episodes", "4", "--out", str(tmp_path)])
    checks = record["results"][0]["checks"]
    assert [c["source"] for c in checks] == [1, 2, 3, 4]
    assert all(c["within_3se"] for c in checks), checks
    assert (tmp_path / "reload_check.json").exists()
    with pytest.raises(SystemExit):
        reload_check.main(["--tasks", "maze"])  # the maze's pool is scripted: no policies ship
    # Without --tasks it checks every task whose sources ship (the maze has none).
    assert reload_check.shipped_tasks() == ["cartpole_swingup", "cartpole_swingup_sparse",
                                            "finger_spin", "halfcheetah", "hopper", "reacher",
                                            "swimmer", "walker2d"]


def test_provenance_prefers_the_named_commit(monkeypatch):
    import provenance
    monkeypatch.setenv("AGPO_COMMIT", "abc1234")
    assert provenance.read_commit() == "abc1234"  # the device's copy may hold a stale .git
    monkeypatch.delenv("AGPO_COMMIT")
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                          cwd=ROOT).stdout.strip()
    dirty = "+dirty" if head and provenance.code_changed(ROOT) else ""
    assert provenance.read_commit() == (head + dirty if head else "unknown")


def test_a_record_names_the_commit_its_process_started_from(tmp_path):
    """Code edited, then committed, while a run goes on does not change the commit its
    record names at the end."""
    git = lambda *a: subprocess.run(["git", "-c", "user.name=t", "-c", "user.email=t@t", *a],
                                    cwd=tmp_path, capture_output=True, text=True, check=True).stdout
    shutil.copy(os.path.join(ROOT, "experiments", "provenance.py"), tmp_path)
    git("init", "-q"), git("add", "."), git("commit", "-qm", "c")
    started = git("rev-parse", "--short", "HEAD").strip()
    run = ("import subprocess, provenance\n"
           "open('later.py', 'w').write('z = 3')\n"
           "g = ['git', '-c', 'user.name=t', '-c', 'user.email=t@t']\n"
           "subprocess.run(g + ['add', '.'], check=True)\n"
           "subprocess.run(g + ['commit', '-qm', 'd'], check=True)\n"
           "print(provenance.commit(), provenance.read_commit())\n")
    env = {k: v for k, v in os.environ.items() if k != "AGPO_COMMIT"}
    out = subprocess.run([sys.executable, "-c", run], cwd=tmp_path, env=env, capture_output=True,
                         text=True, check=True).stdout.split()
    assert out == [started, git("rev-parse", "--short", "HEAD").strip()] and out[0] != out[1]


def test_provenance_says_when_python_files_differ_from_the_commit(tmp_path):
    import provenance
    git = lambda *a: subprocess.run(["git", "-c", "user.name=t", "-c", "user.email=t@t", *a],
                                    cwd=tmp_path, capture_output=True, check=True)
    git("init", "-q")
    (tmp_path / "a.py").write_text("x = 1\n")
    (tmp_path / "r.json").write_text("{}")
    git("add", "."), git("commit", "-qm", "c")
    assert not provenance.code_changed(str(tmp_path))
    (tmp_path / "r.json").write_text("{\"n\": 1}")  # a results file changing is no code change
    assert not provenance.code_changed(str(tmp_path))
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "new.py").write_text("y = 2\n")  # not yet committed
    assert provenance.code_changed(str(tmp_path))
    git("add", "."), git("commit", "-qm", "d")
    (tmp_path / "a.py").write_text("x = 2\n")
    assert provenance.code_changed(str(tmp_path))


def test_a_records_command_names_paths_in_the_checkout_from_its_root():
    # A run in a copy of the tree elsewhere must record a command that reruns in any clone.
    import provenance
    inside = os.path.join(provenance.ROOT, "experiments", "results", "presets", "sweep", "u1")
    assert provenance.command("experiments/fig5.py", [
        "--task", "reacher", "--results", inside, f"--progress={provenance.ROOT}/runs/p",
        "--out", "/elsewhere/demos", "--set", "a=1 b"]) == (
        "python experiments/fig5.py --task reacher --results experiments/results/presets/sweep/u1"
        " --progress=runs/p --out /elsewhere/demos --set 'a=1 b'")
    # A sibling folder whose name starts like the checkout's is not inside it.
    assert provenance.command("x.py", [provenance.ROOT + "2/a"]) == f"python x.py {provenance.ROOT}2/a"


def test_brax_reference_passes_brax_arguments_it_takes(monkeypatch, tmp_path):
    """Every keyword brax_reference passes exists in Brax's ppo.train, with our preset's
    values; its curve record is written per eval. Brax's train itself is replaced by a
    recorder here (a real MJX compile takes minutes on 2 CPU cores)."""
    import inspect
    import brax_reference
    from brax.training.agents.ppo import train as brax_ppo

    real = inspect.signature(brax_ppo.train)
    seen = []

    def fake_train(**kwargs):
        real.bind(**kwargs)  # raises TypeError on a keyword Brax does not take
        seen.append(kwargs)
        for step in (0, kwargs["num_timesteps"]):
            kwargs["progress_fn"](step, {"eval/episode_reward": float(step + kwargs["seed"])})

    monkeypatch.setattr(brax_ppo, "train", fake_train)
    out = tmp_path / "curve.json"
    record = brax_reference.main(["--seeds", "1,2", "--steps", "3000000", "--num-evals", "2",
                                  "--out", str(out)])
    assert [k["seed"] for k in seen] == [1, 2]
    assert seen[0]["num_envs"] == 2048 and seen[0]["batch_size"] == 512
    assert seen[0]["discounting"] == 0.95 and seen[0]["num_updates_per_batch"] == 8
    with open(out) as f:
        saved = json.load(f)
    assert saved == json.loads(json.dumps(record))
    assert [p["eval_return"] for p in saved["seeds"]["2"]] == [2.0, 3000002.0]
    for bad in (["--seeds", "a"], ["--num-evals", "1"], ["--set", "bogus=1"]):
        with pytest.raises(SystemExit):
            brax_reference.main(bad + ["--out", str(out)])


@pytest.mark.slow
def test_fig5_memory_reports_the_cell_program_without_training(tmp_path, capsys):
    """`--memory` compiles a cell's chunk program and reports its bytes; the trainer computes
    V over a rollout one unroll at a time, so XLA's temporaries stay below the activations
    of one hidden layer over the whole batch (the whole-batch V took 20 GB on cartpole)."""
    import fig5
    width, envs, unroll, unrolls = 512, 64, 16, 8
    sets = {"num_envs": envs, "batch_size": envs, "unroll_length": unroll,
            "num_minibatches": unrolls, "value_hidden": f"{width}", "update_epochs": 1,
            "num_evals": 2, "n_trees": 5, "buffer_size": 64, "buffer_insert": 16}
    argv = ["--task", "maze", "--method", "agpo-iforest", "--steps", "20480", "--memory",
            "--results", str(tmp_path)] + [a for k, v in sets.items() for a in ("--set", f"{k}={v}")]
    one = fig5.main(argv + ["--seeds", "1"])
    assert "programs: argument" in capsys.readouterr().out
    assert not any(tmp_path.iterdir())  # nothing trained, nothing written
    whole_batch_layer = envs * unroll * unrolls * width * 4
    assert 0 < one["temp_bytes"] < whole_batch_layer, one
    four = fig5.main(argv + ["--seeds", "4"])
    assert four["argument_bytes"] > 3 * one["argument_bytes"]


def test_preset_sweep_rule_picks_the_best_then_the_bigger_update():
    import preset_sweep

    def rec(mean, std, batch):
        return dict(final_mean=mean, final_std=std, seeds=5,
                    config=dict(num_envs=2048, unroll_length=30, batch_size=batch,
                                num_minibatches=8))
    # u1 is best by more than a standard error of the difference: it wins.
    assert preset_sweep.choose({"playground": rec(300, 10, 1024), "u1": rec(700, 20, 256)}) == "u1"
    # Within one standard error (hypot(89, 89) = 126 > 100): the bigger update wins.
    assert preset_sweep.choose({"playground": rec(600, 200, 1024), "u1": rec(700, 200, 256)}) == "playground"
    with pytest.raises(ValueError):
        preset_sweep.choose({})


def test_every_preset_validates_for_every_method():
    import fig5
    from agpo_jax.config import METHOD_DEFAULTS, METHODS, TrainConfig
    from agpo_jax.presets import PRESETS
    assert set(PRESETS) >= set(fig5.TASKS) | {"maze", "cartpole_swingup"}
    for task, values in PRESETS.items():
        for method in METHODS:
            config = TrainConfig(**{**values, **METHOD_DEFAULTS.get(method, {}), "env": task,
                                    "method": method})
            assert config.total_steps // config.steps_per_update >= config.num_evals, task


def test_shipped_presets_are_the_sweeps_recorded_choices():
    # presets.json names, per swept task, the candidate the rule chose; the preset that
    # agpo_jax ships must train with that cell's recorded settings.
    import preset_sweep
    from agpo_jax.config import TrainConfig, with_added
    from agpo_jax.presets import preset
    with open(os.path.join(preset_sweep.ROOT, "experiments", "results", "presets.json")) as f:
        entries = json.load(f)
    assert {"cartpole_swingup", "finger_spin"} <= set(entries)
    for task, (candidate, rec, sweep) in preset_sweep.chosen_records().items():
        assert entries[task]["candidate"] == candidate, task
        assert entries[task]["sweep"] == os.path.relpath(sweep, preset_sweep.ROOT), task
        family = preset_sweep.FAMILY[preset_sweep.DENSE_OF.get(task, task)]
        keys = set().union(*family.values()) | {"batch_size", "num_minibatches", "unroll_length"}
        shipped = TrainConfig(**{**preset(task), "env": task})
        for key in sorted(keys):
            value = shipped.get(key)
            recorded = with_added(rec["config"])[key]
            assert (list(value) if isinstance(value, tuple) else value) == recorded, (task, key)


def test_presets_md_gives_a_benched_cells_minutes_alone(tmp_path, monkeypatch):
    import preset_sweep
    monkeypatch.setattr(preset_sweep, "BENCH", str(tmp_path))
    bench = {"device": "card", "commit": "abc1234", "settings": ["anneal_learning_rate=true"],
             "results": {"ppo_5": {"steps_per_s": 500_000.0, "train_steps_per_s": 600_000.0,
                                   "compile_s": 60.0, "seeds": 5}}}
    (tmp_path / "hopper.json").write_text(json.dumps(bench))
    (tmp_path / "reacher.json").write_text(json.dumps({"device": "card", "commit": "abc1234",
                                                       "results": {"ppo_5": {"error": "timed out"}}}))
    entries = {"hopper": {"env_steps": 20_000_000}, "reacher": {"env_steps": 10_000_000},
               "swimmer": {"env_steps": 20_000_000}}
    text = "\n".join(preset_sweep.cost_lines(entries))
    # 60 s + 5 x 20M / 500k = 260 s
    assert "| hopper | 500,000 | 600,000 | 60 | 4.3 | card | abc1234 | anneal_learning_rate=true |" in text
    assert "| reacher |" not in text and "Not benched alone: swimmer." in text


def test_a_sparse_tasks_ppo_cell_counts_only_at_its_dense_tasks_ppo_settings():
    import preset_sweep
    from agpo_jax.config import TrainConfig
    base = dict(TrainConfig(env="cartpole_swingup", method="ppo").flat(), env="cartpole_swingup")
    assert preset_sweep.same_ppo(dict(base, env="cartpole_swingup_sparse", keep_warmup_rows=False,
                                      bonus_scale=0.5), base)
    assert not preset_sweep.same_ppo(dict(base, learning_rate=1e-4), base)
    assert not preset_sweep.same_ppo(dict(base, total_steps=1), base)


def test_sweep_candidates_run_the_same_settings_whichever_is_shipped():
    import preset_sweep
    from agpo_jax.presets import preset, source_preset
    # Cartpole ships 4x more updates; its "playground" candidate still runs Playground's.
    assert preset("cartpole_swingup")["batch_size"] == 512
    assert preset_sweep.candidate_settings("cartpole_swingup", "playground") == \
        dict(batch_size=1024, num_minibatches=32)
    for task, family in preset_sweep.FAMILY.items():
        assert set(preset(task)) <= set(source_preset(task)), task
        for candidate, changes in family.items():
            ran = {**preset(task), **preset_sweep.candidate_settings(task, candidate)}
            assert ran == {**source_preset(task), **changes}, (task, candidate)


def test_a_sweep_elsewhere_runs_and_lists_its_own_cells(tmp_path, capsys, monkeypatch):
    import preset_sweep
    command = preset_sweep.fig5_command("hopper", "brax", None, None, str(tmp_path))
    assert command[command.index("--results") + 1] == str(tmp_path / "brax")
    path = preset_sweep.record_path("hopper", "brax", str(tmp_path))
    os.makedirs(os.path.dirname(path))
    open(path, "w").write("{}")
    started = []

    class Waited(Exception):
        pass

    def wait(seconds):
        raise Waited

    monkeypatch.setattr(preset_sweep.subprocess, "Popen", lambda *a, **k: started.append(a[0]))
    monkeypatch.setattr(preset_sweep.time, "sleep", wait)
    with pytest.raises(Waited):  # the first cell left to run is started, then the wait
        preset_sweep.main(["--task", "hopper", "--sweep", str(tmp_path)])
    assert [c[c.index("--results") + 1] for c in started] == [str(tmp_path / "u1")]
    assert os.path.isdir(tmp_path / "logs")
    preset_sweep.main(["--list", "--sweep", str(tmp_path)])
    assert "hopper               done: brax; left: u1, purejaxrl" in capsys.readouterr().out
    diverged = preset_sweep.diverged_path(preset_sweep.record_path("hopper", "u1", str(tmp_path)))
    os.makedirs(os.path.dirname(diverged))
    open(diverged, "w").write("{}")
    preset_sweep.main(["--list", "--sweep", str(tmp_path)])
    assert "hopper               done: brax, u1 (diverged); left: purejaxrl" in capsys.readouterr().out


def test_the_ablation_rule_adopts_only_what_it_says(tmp_path, capsys):
    """agpo_ablations.md's rule on hand-made records: better on both choosing tasks, or
    clearly better on one and within one standard error on the other."""
    sys.path.insert(0, os.path.join(ROOT, "experiments", "analysis"))
    import ablation_table

    def cell(task, setting, method, finals):
        folder = tmp_path / task / setting
        folder.mkdir(parents=True, exist_ok=True)
        with open(folder / f"{task}__{method}.json", "w") as f:
            json.dump({"method": method, "task_return": [finals]}, f)

    spread = [-1.0, 1.0, -1.0, 1.0, 0.0]  # std 0.89: a detector's mean has s.e. 0.4
    for task in ablation_table.CHOOSING_TASKS:
        for method in ablation_table.DETECTORS:
            cell(task, "base", method, [10 + x for x in spread])
            cell(task, "both", method, [10.1 + x for x in spread])
            cell(task, "one", method, [10 + (5 if task == "maze" else -0.2) + x for x in spread])
            cell(task, "mixed", method, [10 + (5 if task == "maze" else -3) + x for x in spread])
            tie = [10 + (0.2 if task == "maze" else -0.2) + x for x in spread]
            cell(task, "base+demo_inputs=state", method, tie)
            cell(task, "base+keep_warmup_rows=false", method, tie)  # the paper's side
            cell(task, "base+quality_buffer=reservoir", method, [7 + x for x in spread])
    decide = lambda alt: ablation_table.decide("base", alt, str(tmp_path))[0]
    assert decide("both") and decide("one") and not decide("mixed")
    # A tie goes to the paper's side of a switch that is ours, unless that side is worse.
    assert decide("base+keep_warmup_rows=false") and not decide("base+demo_inputs=state")
    assert not decide("base+quality_buffer=reservoir")
    assert not ablation_table.decide("both", "base", str(tmp_path))[0]
    # A stand-in reads another setting's cells for the alternative on one task.
    adopt, diffs = ablation_table.decide("base", "mixed", str(tmp_path), {"maze": "both"})
    assert diffs["maze"][0] == pytest.approx(0.1) and diffs["cartpole_swingup_sparse"][0] == \
        pytest.approx(-3.0) and not adopt
    with pytest.raises(SystemExit):
        ablation_table.main(["--decide", "base", "mixed", "--records", str(tmp_path),
                             "--stand-in", "hopper=both"])
    with pytest.raises(ValueError, match="no record of"):
        decide("absent")
    # Each task's cells in its own folder: the cartpole ones moved elsewhere read the same.
    moved = tmp_path / "elsewhere"
    moved.mkdir()
    os.rename(tmp_path / "cartpole_swingup_sparse", moved / "cartpole_swingup_sparse")
    records = {"maze": str(tmp_path), "cartpole_swingup_sparse": str(moved)}
    assert ablation_table.decide("base", "one", records)[0]
    ablation_table.main(["--decide", "base", "mixed", "--records", str(tmp_path),
                         "--records-of", f"cartpole_swingup_sparse={moved}"])
    assert "cartpole_swingup_sparse: mixed - base = -3.00 (s.e. 0.40)" in capsys.readouterr().out


def test_the_beta_rule_compares_each_pair_with_the_shipped_cells(tmp_path, capsys):
    """--decide-beta on hand-made records: each (normalisation, β) program group against the
    base's own cells, on both choosing tasks, each task's records in its own folder."""
    sys.path.insert(0, os.path.join(ROOT, "experiments", "analysis"))
    import ablation_table

    spread = [-1.0, 1.0, -1.0, 1.0, 0.0]
    shipped = {"maze": 0.05, "cartpole_swingup_sparse": 0.1}
    folders = {task: tmp_path / task.split("_")[0] for task in ablation_table.CHOOSING_TASKS}
    for task, records in folders.items():
        for method in ablation_table.DETECTORS:
            base = records / task / "base"
            base.mkdir(parents=True, exist_ok=True)
            (base / f"{task}__{method}.json").write_text(json.dumps(
                {"method": method, "task_return": [[10 + x for x in spread]]}))
            for value, lift in (("true", {0.01: 0.1, 1.0: 5.0}), ("false", {0.01: -5.0, 1.0: 2.0})):
                if task == "maze" and value == "false":
                    lift = {0.01: -5.0, 1.0: -0.2}  # within one s.e. of the shipped cells
                sweep = records / task / f"base+normalize_advantages={value}" / "beta"
                sweep.mkdir(parents=True, exist_ok=True)
                betas = [b for b in lift for _ in spread]
                finals = [10 + lift[b] + x for b in lift for x in spread]
                (sweep / f"{task}__{method}.json").write_text(json.dumps(
                    {"method": method, "beta": betas, "task_return": [finals]}))
    records = {task: str(folder) for task, folder in folders.items()}
    passing, diffs = ablation_table.decide_beta("base", shipped, records)
    # Ahead on both by a little (normalised, 0.01); clearly on both (normalised, 1); clearly
    # on cartpole and within one s.e. on the maze (raw, 1); behind on both (raw, 0.01).
    assert sorted(passing) == [(False, 1.0), (True, 0.01), (True, 1.0)]
    assert diffs[(True, 1.0)]["maze"][0] == pytest.approx(5.0)
    assert diffs[(False, 1.0)]["maze"][0] == pytest.approx(-0.2)
    ablation_table.main(["--decide-beta", "base", "--records", records["maze"], "--records-of",
                         f"cartpole_swingup_sparse={records['cartpole_swingup_sparse']}"])
    out = capsys.readouterr().out
    assert "| raw | 0.01 | -5.00 (0.40) | -5.00 (0.40) | no |" in out and "adopt: (raw, β = 1)" in out
    with pytest.raises(SystemExit):
        ablation_table.main(["--decide-beta", "base", "--records-of", "hopper=x"])
    with pytest.raises(SystemExit):
        ablation_table.main(["--decide-beta", "absent", "--records", records["maze"]])


def test_entropy_probe_records_the_policy_scale(tmp_path, capsys):
    import entropy_probe
    with pytest.raises(SystemExit):
        entropy_probe.main(["--estimators", "exact", "--out", str(tmp_path / "x.json")])
    assert "exact not in rollout, resample" in capsys.readouterr().err
    out = tmp_path / "probe.json"
    entropy_probe.main(["--estimators", "resample", "--seeds", "2", "--steps", "20000",
                        "--evals", "2", "--runs", str(tmp_path / "runs"), "--out", str(out)])
    with open(out) as f:
        record = json.load(f)
    probe = record["by_estimator"]["resample"]
    assert len(probe["curve"]) == 2 and len(probe["policy"]) == 2
    scale = probe["policy"][0]["scale"]
    assert 0 < scale["q10"] <= scale["q50"] <= scale["q90"]
    assert {"command", "commit", "device", "date"} <= set(record)


def test_main_job_records_each_method_and_overwrites_nothing(tmp_path, capsys):
    import main_job
    with pytest.raises(SystemExit):
        main_job.main(["--methods", "ppo,sac", "--out", str(tmp_path)])
    assert "--methods: sac is not one of" in capsys.readouterr().err
    main_job.main(["--methods", "ppo", "--seeds", "2", "--out", str(tmp_path),
                   "--total-steps", "20480", "--num-evals", "1"])
    with open(tmp_path / "maze_main_job.json") as f:
        record = json.load(f)
    run = record["methods"]["ppo"]
    assert len(run["final_by_seed"]) == 2 and 20480 <= run["env_steps"] < 40000
    assert run["command"] == ("python -m agpo_jax.train --method ppo --seeds 2 --total-steps "
                              "20480 --num-evals 1 --out OUT --quiet --no-plot")
    assert (tmp_path / "maze_main_job" / "ppo" / "metrics.csv").exists()
    with pytest.raises(SystemExit):  # a second run would overwrite the record
        main_job.main(["--methods", "ppo", "--out", str(tmp_path)])
    assert "nothing is overwritten" in capsys.readouterr().err


def test_targets_reads_both_measures_and_refuses_bad_folders(tmp_path, capsys):
    """targets.py on hand-made records: finals and the last chunk's training return, each
    comparison's difference and standard error, and a one-line error for a bad folder."""
    sys.path.insert(0, os.path.join(ROOT, "experiments", "analysis"))
    import targets

    def cell(folder, method, finals, train, share=(0.0, 0.2, 0.05, 1.0), name=None):
        folder.mkdir(exist_ok=True)
        record = {"method": method, "task_return": [[0.0] * 4, finals],
                  "diagnostics": {"train/episode_return": [[None] * 4, train],
                                  "train/rewarded_episode_share": [[0.0] * 4, list(share)]}}
        with open(folder / (name or f"task__{method}.json"), "w") as f:
            json.dump(record, f)

    cell(tmp_path / "c", "ppo", [0.0, 0.0, 10.0, 10.0], [5.0, 5.0, 5.0, 5.0])
    cell(tmp_path / "c", "rnd", [0.0, 0.0, 0.0, 0.0], [None, 1.0, 1.0, 1.0])
    cell(tmp_path / "a", "agpo-iforest", [10.0, 10.0, 10.0, 10.0], [5.0, 5.0, 5.0, 5.0])
    cells = targets.load([tmp_path / "c", tmp_path / "a"], "task", reached=0.0)
    assert cells["ppo"]["reached"] == 2 and cells["agpo-iforest"]["reached"] == 4
    found = {(l, r, m): (d, se) for l, r, m, d, se in targets.comparisons(cells)}
    assert found[("agpo-iforest", "ppo", "final")] == pytest.approx((5.0, 2.5))
    assert found[("agpo-iforest", "ppo", "train")] == pytest.approx((0.0, 0.0))
    assert found[("rnd", "ppo", "train")] == pytest.approx((-4.0, 0.0))  # the None is left out
    text = targets.table(cells, source1=20.0)
    assert "| agpo-iforest | 10.0 ± 0.0 | 4 of 4 | 2 of 4 | 5.0 ± 0.0 | 31.2% | 50% |" in text
    assert "| agpo-iforest − ppo | final | +5.0 (2.5) | clear |" in text
    # A sweep's programs pooled with the cell: 8 runs of one method.
    cell(tmp_path / "b", "agpo-iforest", [0.0, 0.0, 0.0, 2.0], [1.0, 1.0, 1.0, 1.0],
         share=(0.5, 0.5, 0.5, 0.5), name="sweep.json")
    targets.main(["--task", "task", "--agpo", str(tmp_path / "a"), "--contenders",
                  str(tmp_path / "c"), "--source1", "20", "--pool", str(tmp_path / "b" / "sweep.json")])
    out = capsys.readouterr().out
    assert "| agpo-iforest | 5.2 ± 4.8 | 5 of 8 | 6 of 8 | 3.0 ± 2.0 | 40.6% | 26% |" in out
    with pytest.raises(SystemExit):
        targets.main(["--task", "task", "--agpo", str(tmp_path / "none"), "--contenders",
                      str(tmp_path / "c"), "--source1", "1"])
    assert "is not a folder" in capsys.readouterr().err


def test_targets_compares_demo_learners_of_one_pool_only(tmp_path, capsys):
    """A later --contenders folder's record replaces an earlier one's; records that learned
    from two demo pools stop the script with a line that names them."""
    sys.path.insert(0, os.path.join(ROOT, "experiments", "analysis"))
    import targets

    def cell(folder, method, finals, pool=None):
        folder.mkdir(exist_ok=True)
        record = {"method": method, "task_return": [finals],
                  "demos": pool and {"file": f"{pool}.npz", "sha256": pool * 8}}
        (folder / f"task__{method}.json").write_text(json.dumps(record))

    cell(tmp_path / "old", "ppo", [0.0, 2.0])
    cell(tmp_path / "old", "pofd", [0.0, 0.0], pool="dense")
    cell(tmp_path / "new", "pofd", [4.0, 4.0], pool="sparse")
    cell(tmp_path / "a", "agpo-iforest", [8.0, 8.0], pool="sparse")
    args = ["--task", "task", "--agpo", str(tmp_path / "a"), "--source1", "10"]
    targets.main(args + ["--contenders", str(tmp_path / "old"), "--contenders", str(tmp_path / "new")])
    out = capsys.readouterr().out
    assert "Demo pool: sparse.npz (sha256 sparsesparse)." in out
    assert "| pofd | 4.0 ± 0.0 |" in out and "| agpo-iforest − pofd | final | +4.0 (0.0) | clear |" in out
    with pytest.raises(SystemExit):
        targets.main(args + ["--contenders", str(tmp_path / "old")])
    err = capsys.readouterr().err
    assert "different demo pools (agpo-iforest: sparse.npz (sparsesparse); pofd: dense.npz" in err


def test_eval_swings_counts_collapses_from_eval_to_eval(tmp_path, capsys):
    sys.path.insert(0, os.path.join(ROOT, "experiments", "analysis"))
    import numpy as np
    import eval_swings

    def record(name, *runs, steps=(1, 10, 20, 30)):
        path = tmp_path / name
        path.write_text(json.dumps({"steps": list(steps),
                                    "task_return": [list(x) for x in zip(*runs)]}))
        return str(path)

    # From step 10 on: run 1 collapses at its one chance (500 -> 0), run 2 holds at both
    # of its chances; run 3 never reaches 300. The step-1 eval of 900 is left out.
    a = record("a.json", (900, 500, 0, 400), (0, 350, 320, 330), (0, 0, 50, 0))
    out = eval_swings.main(["--from-step", "10", "--group", "A", a, "--group", "B",
                            record("b.json", (0, 0, 0, 0))])
    assert out["A"]["runs"] == 3 and (out["A"]["opportunities"], out["A"]["collapses"]) == (3, 1)
    assert out["A"]["runs_with_collapse"] == 1
    assert out["A"]["mean_abs_change"][0] == pytest.approx(np.mean([450, 20, 50]))
    assert out["A"]["last3"][0] == pytest.approx(np.mean([300, 1000 / 3, 50 / 3]))
    d, se = eval_swings.share_difference(1, 1, 0, 4)  # degenerate shares still get an error
    assert d == 1.0 and se > 0.2
    assert "- B − A, collapse_share: no cases" in capsys.readouterr().out
    for argv, message in (([a], "expected --group NAME FILE..."),
                          (["--group", "A"], "has no records"),
                          (["--group", "A", a, record("c.json", (0, 1), steps=(1, 2))],
                           "eval steps differ"),
                          (["--group", "A", str(tmp_path / "none.json")], "no such record"),
                          (["--from-step", "30", "--group", "A", a], "fewer than two evals")):
        with pytest.raises(SystemExit):
            eval_swings.main(argv)
        assert message in capsys.readouterr().err


def test_motion_tells_balancing_from_swinging_through(tmp_path, capsys):
    """motion.py's measures on made-up cartpole observations: a balance at the top, one off
    the centre, a pole that spins through the top each revolution, and one that hangs."""
    sys.path.insert(0, os.path.join(ROOT, "experiments", "analysis"))
    import numpy as np
    import motion

    steps = 1000
    theta = {"balance": np.where(np.arange(steps + 1) < 50, np.pi, 0.0),
             "spin": np.arange(steps + 1) * 0.05,  # a revolution in about 126 steps
             "hang": np.full(steps + 1, np.pi)}
    rows = {}
    for name, angle in theta.items():
        obs = np.zeros((steps + 1, 1, 5))
        obs[..., 1], obs[..., 2], obs[..., 4] = np.cos(angle)[:, None], np.sin(angle)[:, None], 0.0
        if name == "spin":
            obs[..., 4] = 6.0
        rows[name] = motion.motion(obs, np.ones((steps + 1, 1)))
    off = np.zeros((steps + 1, 1, 5))
    off[..., 0], off[..., 1] = 0.6, 1.0
    rows["off"] = motion.motion(off, np.ones((steps + 1, 1)))

    assert rows["balance"]["longest"] == steps + 1 - 50 and rows["balance"]["passes"] == 1
    assert motion.pattern(rows["balance"]) == "balances"
    assert motion.pattern(dict(rows["balance"], longest=50)) == "holds briefly"
    assert motion.pattern(rows["off"]) == "balances off-centre" and rows["off"]["off_centre"] == 1
    assert rows["spin"]["passes"] >= 7 and rows["spin"]["longest"] <= 5
    assert rows["spin"]["speed_at_top"] == 6.0 and motion.pattern(rows["spin"]) == "swings through"
    assert rows["hang"]["upright"] == 0 and motion.pattern(rows["hang"]) == "stays below"

    maze = tmp_path / "maze_policies.npz"
    np.savez(maze, header=np.array(json.dumps({"env": "maze", "sources": [{}]})))
    with pytest.raises(SystemExit):
        motion.main([str(maze)])
    assert "holds maze policies; this reads cartpole motion only" in capsys.readouterr().err
    record = tmp_path / "cell.json"  # a fig5 record where the policies were meant
    record.write_text("{}")
    with pytest.raises(SystemExit):
        motion.main([str(record)])
    assert "cell.json: not a source-policy file" in capsys.readouterr().err
    assert motion.labels(["a/x/p.npz", "a/y/p.npz"]) == {"a/x/p.npz": "x/p.npz", "a/y/p.npz": "y/p.npz"}
    assert motion.labels(["a/x/p.npz"]) == {"a/x/p.npz": "p.npz"}


def test_final_bonus_splits_cartpole_steps_into_three_regions(tmp_path, capsys):
    """final_bonus.py's regions on made-up observations: centred upright (the reward's),
    upright off the centre, and below; each factor's mean over the live steps of each."""
    sys.path.insert(0, os.path.join(ROOT, "experiments", "analysis"))
    import numpy as np
    import final_bonus

    obs = np.zeros((4, 5))
    obs[:, 1] = [1.0, 1.0, 0.0, 1.0]   # cos theta: upright, upright, sideways, upright
    obs[:, 0] = [0.0, 0.6, 0.0, -0.1]  # cart x: centred, off, centred, centred
    region = final_bonus.region_of(obs)
    assert region.tolist() == [0, 1, 2, 0]
    factors = {"A_q": np.array([0.2, 0.8, 0.5, 0.4]), "1 - A_d": np.array([0.5, 0.5, 0.1, 0.7]),
               "B": np.array([0.1, 0.4, 0.05, 0.28])}
    live = np.array([True, True, True, False])  # the last step is after the episode ended
    out = final_bonus.by_region(factors, region, live)
    assert out["rewarded"] == dict(share=pytest.approx(1 / 3), **{"A_q": 0.2, "1 - A_d": 0.5, "B": 0.1})
    assert out["upright off the centre"]["A_q"] == 0.8 and out["below"]["B"] == 0.05
    empty = final_bonus.by_region(factors, region, np.zeros(4, bool))
    assert np.isnan(empty["rewarded"]["B"]) and empty["rewarded"]["share"] == 0.0
    # A cartpole AGPO record without a detectors file is refused, by name.
    record = tmp_path / "r.json"
    record.write_text(json.dumps({"method": "agpo-iforest", "config": {"env": "cartpole_swingup_sparse"}}))
    with pytest.raises(SystemExit):
        final_bonus.main([str(record)])
    assert "kept no final detectors" in capsys.readouterr().err


def test_centring_tells_a_centred_balance_from_one_off_the_centre(tmp_path, capsys):
    """centring.py's outcome of one start, from made-up observations over its last half:
    in the reward's region, upright at the band's edge, or fallen; and its input checks."""
    sys.path.insert(0, os.path.join(ROOT, "experiments", "analysis"))
    import numpy as np
    import centring

    steps = 100
    obs = np.zeros((steps + 1, 5))
    obs[:, 1] = 1.0                                   # upright throughout
    obs[:, 0] = np.linspace(1.0, 0.1, steps + 1)      # carried into the band by step ~80
    assert centring.outcome(obs)["outcome"] == "holds off the centre"  # in it on < half
    obs[:, 0] = np.where(np.arange(steps + 1) < 40, 1.0, 0.1)
    row = centring.outcome(obs)
    assert row["outcome"] == "centres" and row["rewarded"] == 1.0
    assert row["cart"] == pytest.approx(0.1)
    obs[:, 0] = 0.26                                  # at the edge of the band: no reward
    assert centring.outcome(obs)["outcome"] == "holds off the centre"
    obs[:, 1] = -1.0                                  # hanging
    assert centring.outcome(obs) == dict(rewarded=0.0, upright=0.0, cart=pytest.approx(0.26),
                                         outcome="drops")
    maze = tmp_path / "maze_policies.npz"
    np.savez(maze, header=np.array(json.dumps({"env": "maze", "sources": [{}]})))
    for argv, error in (([str(maze)], "this reads cartpole only"),
                        ([str(maze), "--starts", "1,x"], "comma-separated numbers")):
        with pytest.raises(SystemExit):
            centring.main(argv)
        assert error in capsys.readouterr().err


def test_demo_likeness_splits_steps_by_the_sparse_reward(capsys):
    """demo_likeness.py on made-up steps and demos, and A_d fitted from an AGPO record's
    config (the maze's, which fits in a second)."""
    sys.path.insert(0, os.path.join(ROOT, "experiments", "analysis"))
    import numpy as np
    import demo_likeness
    from agpo_jax.config import TrainConfig
    from agpo_jax.demos import Demos

    obs = np.zeros((4, 5))
    obs[:, 1] = [1.0, 1.0, 0.0, 1.0]    # cos θ: upright, upright, horizontal, upright
    obs[:, 0] = [0.0, 0.1, 0.0, 0.5]    # cart x: the last is off the centre
    assert demo_likeness.in_reward_region(obs).tolist() == [True, True, False, False]
    row = demo_likeness.split(np.array([0.9, 0.7, 0.2, 0.4]), demo_likeness.in_reward_region(obs),
                              np.array([True, True, True, False]))
    assert row["steps"] == 3 and row["rewarded"] == 2 / 3
    assert row["on_reward"] == 0.8 and row["off_reward"] == 0.2

    # two trajectories of two pairs: a pair counts by its successor in the same trajectory
    demos = Demos(obs=obs, action=np.zeros((4, 1)), trajectory=np.array([0, 0, 1, 1]),
                  source=np.zeros(4, int), returns=np.zeros(2), header={})
    row = demo_likeness.demo_rows(demos, lambda o, a: np.array([0.1, 0.3, 0.5, 0.7]))
    assert row["steps"] == 2 and row["rewarded"] == 0.5  # pair 0 -> upright; pair 2 -> off-centre
    assert row["on_reward"] == 0.1 and row["off_reward"] == 0.5

    record = dict(method="agpo-iforest", config=TrainConfig(env="maze", method="agpo").flat())
    config, demos, likeness = demo_likeness.demo_detector(record)
    scores = likeness(demos.obs, demos.action)
    far = likeness(demos.obs + 50.0, demos.action + 50.0)
    assert scores.shape == (demos.num_pairs,) and ((0 <= scores) & (scores <= 1)).all()
    assert scores.mean() > far.mean() + 0.1  # the demos' own pairs are the demo-like ones


def test_demo_likeness_takes_only_an_agpo_cartpole_record(tmp_path, capsys):
    sys.path.insert(0, os.path.join(ROOT, "experiments", "analysis"))
    import demo_likeness
    for method, env, message in (("ppo", "cartpole_swingup_sparse", "give an AGPO cell's record"),
                                 ("agpo-iforest", "maze", "this reads cartpole only")):
        path = tmp_path / f"{method}.json"
        path.write_text(json.dumps(dict(method=method, config=dict(env=env))))
        with pytest.raises(SystemExit):
            demo_likeness.main([str(path)])
        assert message in capsys.readouterr().err


def test_reacher_terms_splits_the_return_and_reads_only_reacher_files(capsys):
    import numpy as np
    sys.path.insert(0, os.path.join(ROOT, "experiments", "analysis"))
    import reacher_terms
    from agpo_jax.demos import sources_path
    # Two episodes of 3 steps; the tip is 0.3, 0.2, 0.1, 0.0 from the target (3-4-5 vectors).
    distance = np.array([0.3, 0.2, 0.1, 0.0])
    obs = np.zeros((4, 2, 11))
    obs[..., -3] = 0.6 * distance[:, None]
    obs[..., -2] = 0.8 * distance[:, None]
    actions = np.zeros((4, 2, 2))
    actions[:, 0, 0] = [0.5, 0.5, 0.0, 1.0]  # the last action acts after the episode
    out = reacher_terms.terms(obs, actions)
    assert out["distance_term"] == pytest.approx(-0.3)
    assert out["control_term"] == pytest.approx(-(0.25 + 0.25) / 2)
    assert out["distance_at"] == pytest.approx({"0": 0.3})  # AT's later steps are past T
    assert out["abs_action_at"] == pytest.approx({"0": 0.125})  # over episodes and joints
    for argv, message in (([sources_path("cartpole_swingup")], "this reads reacher only"),
                          ([sources_path("cartpole_swingup"), "--scales", "1,x"], "--scales '1,x'"),
                          (["nope.npz", "--scales", "0,1"], "every factor must be above 0")):
        with pytest.raises(SystemExit):
            reacher_terms.main(argv)
        assert message in capsys.readouterr().err


def test_a_later_round_of_candidates_joins_the_choice_only_when_complete(tmp_path):
    import preset_sweep
    task, (first, second, *_) = "finger_spin", preset_sweep.ROUNDS["finger_spin"]
    config = dict(num_envs=2048, batch_size=256, num_minibatches=8, unroll_length=30)

    def record(candidate, mean):
        path = preset_sweep.record_path(task, candidate, str(tmp_path))
        os.makedirs(os.path.dirname(path), exist_ok=True)
        with open(path, "w") as f:
            json.dump(dict(final_mean=mean, final_std=1.0, seeds=5, config=config,
                           env_steps_per_seed=20_000_000, gpu_minutes=1.0, device="card"), f)

    for i, candidate in enumerate(list(first)[:-1]):
        record(candidate, 100.0 + i)
    assert preset_sweep.decided(task, str(tmp_path)) == {}  # the first round is incomplete
    record(list(first)[-1], 50.0)
    assert set(preset_sweep.decided(task, str(tmp_path))) == set(first)
    newcomer, *others = list(second)
    record(newcomer, 900.0)  # the best cell, but its round is not complete
    assert set(preset_sweep.decided(task, str(tmp_path))) == set(first)
    assert "(before " + newcomer + ")" in preset_sweep.report(str(tmp_path))
    for candidate in others:
        record(candidate, 10.0)
    decided = preset_sweep.decided(task, str(tmp_path))
    assert set(decided) == set(first) | set(second) and preset_sweep.choose(decided) == newcomer


def test_a_diverged_candidate_completes_its_round_and_is_never_chosen(tmp_path):
    import preset_sweep
    from fig5 import diverged_path
    task, (first, *_) = "swimmer", preset_sweep.ROUNDS["swimmer"]
    config = dict(num_envs=2048, batch_size=256, num_minibatches=8, unroll_length=20,
                  total_steps=20_000_000)
    names = list(first)
    for i, candidate in enumerate(names):
        path = preset_sweep.record_path(task, candidate, str(tmp_path))
        os.makedirs(os.path.dirname(path), exist_ok=True)
        rec = dict(seeds=5, config=config, device="card")
        if i == 0:  # the best so far when it stopped
            path = diverged_path(path)
            rec.update(diverged="non-finite value gradient norm at update 99 of seed 4")
        else:
            rec.update(final_mean=10.0 * i, final_std=1.0, env_steps_per_seed=20_000_000,
                       gpu_minutes=1.0)
        with open(path, "w") as f:
            json.dump(rec, f)
    decided = preset_sweep.decided(task, str(tmp_path))
    assert set(decided) == set(first) and preset_sweep.choose(decided) == names[-1]
    table = preset_sweep.report(str(tmp_path))
    assert f"| {names[0]} | 40,960 | 488 | diverged: non-finite value gradient norm" in table
    assert f"{names[0]} diverged" in " ".join(preset_sweep.readings(str(tmp_path)))
    with pytest.raises(ValueError, match="no recorded candidate finished"):
        preset_sweep.choose({names[0]: decided[names[0]]})


def test_the_curves_are_drawn_when_a_candidate_diverged_before_its_first_eval(tmp_path,
                                                                             monkeypatch):
    # Swimmer's brax_g9999 stopped at update 6, before any eval: its record has no curve.
    import preset_sweep
    from fig5 import diverged_path
    sweep, out = tmp_path / "sweep", tmp_path / "out"
    monkeypatch.setattr(preset_sweep, "SWEEP", str(sweep))
    monkeypatch.setattr(preset_sweep, "ARCHIVE", str(tmp_path / "archive"))
    monkeypatch.setattr(preset_sweep, "PPO_CELLS", ())
    task, (first, *_) = "swimmer", preset_sweep.ROUNDS["swimmer"]
    config = dict(num_envs=2048, batch_size=256, num_minibatches=8, unroll_length=20)
    for i, candidate in enumerate(first):
        path = preset_sweep.record_path(task, candidate, str(sweep))
        os.makedirs(os.path.dirname(path), exist_ok=True)
        rec = dict(seeds=2, config=config, device="card", steps=[], task_return=[])
        if i == 0:
            path = diverged_path(path)
            rec.update(diverged="non-finite value gradient norm at update 6 of seed 1")
        else:
            rec.update(final_mean=1.0 + i, final_std=0.5, env_steps_per_seed=40_960,
                       gpu_minutes=1.0, commit="c", command="x", steps=[20_480, 40_960],
                       task_return=[[0.0, 1.0], [1.0, 2.0 + i]])
        with open(path, "w") as f:
            json.dump(rec, f)
    written = preset_sweep.write(str(out))
    assert str(out / "presets" / "swimmer.png") in written
    with open(out / "presets.json") as f:
        assert json.load(f)[task]["candidate"] == list(first)[-1]


def test_every_sweep_candidate_is_a_valid_cell_of_its_task():
    # A candidate that fails its config's checks would only fail on the card.
    import preset_sweep
    from agpo_jax.resolve import resolve
    for task, family in preset_sweep.FAMILY.items():
        for candidate in family:
            config = resolve(dict(env=task, method="ppo",
                                  **preset_sweep.candidate_settings(task, candidate)))
            assert config.total_steps // config.steps_per_update >= config.num_evals, (task, candidate)
            for key, value in family[candidate].items():
                assert config.get(key) == value, (task, candidate, key)
