import csv
import os
import sys

import numpy as np
import pytest

from agpo_jax import cli

TINY = ["--env", "maze", "--num-envs", "8", "--batch-size", "8", "--num-minibatches", "2",
        "--unroll-length", "5", "--update-epochs", "1", "--num-evals", "3", "--num-eval-envs", "2",
        "--steps", "480", "--n-trees", "5", "--buffer-size", "64", "--buffer-insert", "16",
        "--policy-hidden", "8", "--value-hidden", "8", "--quiet"]


def read_rows(out):
    with open(os.path.join(out, "metrics.csv")) as f:
        return list(csv.DictReader(f))


def test_cli_smoke_writes_outputs(tmp_path, capsys):
    out = str(tmp_path / "run")
    result = cli.run(TINY + ["--seeds", "2", "--out", out, "--tensorboard"])
    rows = read_rows(out)
    assert len(rows) == 3 and "return_seed1" in rows[0]
    for name in ("config.json", "metrics.csv", "learning_curve.png", "checkpoints", "tensorboard"):
        assert os.path.exists(os.path.join(out, name)), name
    text = capsys.readouterr().out
    assert "compile" in text and "demo Source 1" in text and "agpo (iforest)" in text
    assert [int(r["step"]) for r in rows] == [row["step"] for row in result["rows"]]


PROBE = ["--env", "probe_target", "--method", "ppo", "--num-envs", "16", "--batch-size", "16",
         "--num-minibatches", "1", "--unroll-length", "4", "--update-epochs", "2",
         "--num-evals", "4", "--num-eval-envs", "8", "--steps", "512", "--learning-rate", "0.03",
         "--policy-hidden", "8", "--value-hidden", "8", "--quiet", "--no-plot"]


@pytest.mark.slow
def test_eval_batch_gives_the_rows_of_one_eval_per_chunk_and_resumes(tmp_path):
    """On a probe whose eval return moves with the policy and the key."""
    one, two, parts = (str(tmp_path / name) for name in ("one", "two", "parts"))
    cli.run(PROBE + ["--seeds", "2", "--out", one])
    cli.run(PROBE + ["--seeds", "2", "--out", two, "--eval-batch", "2"])
    cli.run(PROBE + ["--seeds", "2", "--out", parts, "--eval-batch", "2", "--stop-after", "2"])
    assert len(read_rows(parts)) == 2
    with pytest.raises(SystemExit):  # 2 evals done: a batch of 4 cannot go on from there
        cli.run(["--out", parts, "--resume", "--quiet", "--eval-batch", "4"])
    cli.run(["--out", parts, "--resume", "--quiet", "--no-plot", "--eval-batch", "2"])
    a = read_rows(one)
    returns = lambda rows: [[float(r[f"task_return_seed{s}"]) for s in (0, 1)] for r in rows]
    assert len({round(x, 4) for x in np.ravel(returns(a))}) > 4  # the returns do move
    for b in (read_rows(two), read_rows(parts)):
        assert [r["step"] for r in a] == [r["step"] for r in b]
        np.testing.assert_allclose(returns(a), returns(b), rtol=1e-5, atol=1e-6)


def test_the_default_eval_batch_is_one_on_a_cpu_and_a_fifth_of_the_evals_on_a_gpu(monkeypatch):
    import jax

    from agpo_jax import runs
    from agpo_jax.resolve import resolve

    config = resolve(dict(env="halfcheetah", method="ppo"))  # 20 evals, config.eval_batch 10
    options = runs.RunOptions(out="unused")
    fail = lambda message: pytest.fail(message)
    assert (config.num_evals, config.eval_batch) == (20, 10)
    assert runs.check_batching(options, config, None, fail) == 1
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    assert runs.check_batching(options, config, None, fail) == 4
    assert runs.check_batching(options, config, 6, fail) == 2  # resumes where 6 evals are saved
    options.stop_after = 5
    assert runs.check_batching(options, config, None, fail) == 1
    options.eval_batch = 0  # asked for: the config's batch, whatever the card
    options.stop_after = None
    assert runs.check_batching(options, config, None, fail) == 10


@pytest.mark.parametrize("argv, message", [
    (["--env", "nope"], "unknown env 'nope'"),
    (["--num-envs", "ten"], "expected int"),
    (["--batch-size", "10", "--num-minibatches", "3"], "not a multiple of num_envs"),
    (["--steps", "10"], "fewer than one update"),
    (["--resume"], "--resume needs --out"),
    (["--num-evals", "3", "--eval-batch", "2"], "--eval-batch 2: give a divisor of num_evals (3)"),
    (["--num-evals", "4", "--eval-batch", "2", "--stop-after", "1"], "--stop-after 1"),
])
def test_bad_flags_fail_before_compile(argv, message, capsys):
    with pytest.raises(SystemExit) as exit_info:
        cli.run(argv)
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err


def test_bad_demo_file_is_named(tmp_path, capsys):
    bad = tmp_path / "bad.npz"
    np.savez(bad, obs=np.zeros((3, 2)))
    with pytest.raises(SystemExit) as exit_info:
        cli.main(TINY + ["--demos", str(bad), "--out", str(tmp_path / "r")])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert str(bad) in err and "missing key(s)" in err


def test_help_lists_every_config_field(capsys):
    with pytest.raises(SystemExit):
        cli.run(["--help"])
    text = capsys.readouterr().out
    for flag in ("--bonus-scale", "--refit-every", "--n-trees", "--seeds", "--resume", "--demo-mix"):
        assert flag in text
    assert "(default: 64)" in text and "(default: None)" not in text  # the field's own default


def test_set_assignments_parse_like_the_flags():
    from agpo_jax.config import parse_assignments
    assert parse_assignments(["normalize_observations=false", "policy_hidden=8,8",
                              "total_steps=2e6"]) == dict(normalize_observations=False,
                                                          policy_hidden=(8, 8),
                                                          total_steps=2_000_000)
    with pytest.raises(ValueError, match="unknown config field 'nope'"):
        parse_assignments(["nope=1"])
    with pytest.raises(ValueError, match="write it as FIELD=VALUE"):
        parse_assignments(["num_envs"])


@pytest.mark.slow
def test_play_evaluates_a_run_and_draws_the_maze(tmp_path, capsys):
    from agpo_jax import play
    out = str(tmp_path / "run")
    cli.run(TINY + ["--out", out, "--no-plot"])
    assert f"watch the policy: python -m agpo_jax.play {out} --picture" in capsys.readouterr().out
    picture = str(tmp_path / "paths.png")
    play.main([out, "--episodes", "4", "--picture", picture])
    text = capsys.readouterr().out
    assert "maze: return -3.00 ± 0.00 over 4 episodes" in text  # a 480-step policy misses
    from matplotlib.image import imread
    image = imread(picture)
    assert image.shape[0] > 200 and image[..., :3].std() > 0.05  # walls, goal and paths
    with pytest.raises(SystemExit) as info:
        play.main([str(tmp_path), "--episodes", "4"])
    assert info.value.code == 2 and "does not exist; give a run folder" in capsys.readouterr().err
    play.main([out, "--episodes", "2", "--step", "2"])  # the run keeps evals 2 and 3
    assert "over 2 episodes" in capsys.readouterr().out
    # --sample: the same episodes' starts, the actions drawn (reproducibly, by --seed).
    import jax
    from agpo_jax.api import load_policy
    policy, key = load_policy(out), jax.random.PRNGKey(3)
    paths = [play.rollout("maze", policy, 2, key, 40, sample=s)[1] for s in (False, True, True)]
    np.testing.assert_array_equal(paths[0][0], paths[1][0])
    assert not np.allclose(paths[0], paths[1]) and np.array_equal(paths[1], paths[2])
    play.main([out, "--episodes", "2", "--sample"])
    assert "seed 0's policy, sampled)" in capsys.readouterr().out
    for argv, message in [(["--step", "1"], "keeps the checkpoints of evals [2, 3], not 1"),
                          (["--video", "v.mp4"], "the maze has no 3-D model; draw its paths"),
                          (["--video", "v.avi"], "give a file ending in .mp4, .gif, .html")]:
        with pytest.raises(SystemExit) as info:
            play.main([out] + argv)
        err = capsys.readouterr().err
        assert info.value.code == 2 and message in err and len(err.strip().splitlines()) == 1, err


@pytest.mark.parametrize("argv, message", [
    ([], "give a run folder or --source TASK:N"),
    (["runs/x", "--source", "halfcheetah:1"], "give a run folder or --source TASK:N"),
    (["--source", "halfcheetah"], "write it as TASK:N"),
    (["--source", "atari:1"], "unknown env 'atari'"),
    (["--source", "maze:1"], "no demonstrator policies ship for maze"),
    (["--source", "halfcheetah:5"], "halfcheetah ships Sources 1..4"),
    (["--source", "halfcheetah:1", "--picture", "p.png"], "--picture draws maze runs"),
    (["--source", "nope.npz:1"], "nope.npz does not exist"),
    (["--source", "agpo_jax/data/halfcheetah_sources.npz:9"], "holds policies 1..4"),
])
def test_play_source_flags_fail_in_one_line(argv, message, capsys):
    from agpo_jax import play
    with pytest.raises(SystemExit) as info:
        play.main(argv)
    err = capsys.readouterr().err
    assert info.value.code == 2 and message in err and len(err.strip().splitlines()) == 1, err


def test_play_source_plays_the_shipped_demonstrator(capsys, monkeypatch):
    # The episodes themselves are the reload check's (test_experiments); here, that --source
    # hands play the source's own policy: its action on an observation is the file's.
    import jax.numpy as jnp
    from agpo_jax import play
    from agpo_jax.demos import policies, sources_path
    seen = {}

    def rollout(env_name, policy, episodes, key, episode_length=None, sample=False):
        seen.update(env=env_name, action=np.asarray(policy(jnp.ones((3, 5)))), sample=sample)
        return np.array([1.0, 3.0]), None, None

    monkeypatch.setattr(play, "rollout", rollout)
    play.main(["--source", "cartpole_swingup:2", "--episodes", "2"])
    assert "cartpole_swingup: return 2.00 ± 1.00 over 2 episodes (Source 2's policy" in \
        capsys.readouterr().out
    expected = policies.load_policy(sources_path("cartpole_swingup"), 1).act(jnp.ones((3, 5)))
    assert seen["env"] == "cartpole_swingup" and seen["action"].shape == (3, 1)
    np.testing.assert_allclose(seen["action"], np.asarray(expected), rtol=1e-6)
    play.main(["--source", "cartpole_swingup:2", "--episodes", "2", "--sample"])
    assert "(Source 2's policy, sampled)" in capsys.readouterr().out
    # Any policy file by its path: its env from the file's header.
    seen.clear()
    play.main(["--source", sources_path("cartpole_swingup") + ":2", "--episodes", "2"])
    assert "(Source 2's policy" in capsys.readouterr().out and seen["env"] == "cartpole_swingup"
    np.testing.assert_allclose(seen["action"], np.asarray(expected), rtol=1e-6)


def test_a_policy_samples_its_distribution_with_a_key_and_acts_its_mean_without():
    import jax
    import jax.numpy as jnp

    from agpo_jax.nn import make_policy_fn, networks, normalizer
    net = networks.make_policy_network(3, 2, (8,), final_scale=1.0)
    params = net.init(jax.random.PRNGKey(0))
    act = make_policy_fn(net.apply, True)(params, normalizer.init(3))
    obs = jnp.linspace(-1, 1, 12).reshape(4, 3)
    mean = np.tanh(np.split(np.asarray(net.apply(params, obs)), 2, axis=-1)[0])
    np.testing.assert_allclose(np.asarray(act(obs)), mean, rtol=1e-6)
    draws = np.stack([np.asarray(act(obs, jax.random.PRNGKey(k))) for k in range(400)])
    assert np.abs(draws).max() < 1 and draws.std(0).min() > 0.05  # drawn, inside the box
    # The draws' mean in the raw space is the network's mean.
    np.testing.assert_allclose(np.arctanh(draws).mean(0), np.arctanh(mean), atol=0.15)


@pytest.mark.parametrize("argv, message", [
    (["--env", "maze", "--video-every", "1"], "the maze has no 3-D model"),
    (["--env", "brax:ant", "--video-every", "-1"], "--video-every -1: give 0"),
    (["--env", "brax:ant", "--video-every", "0"], "ffmpeg is not on PATH"),  # mp4 by default
    (["--env", "playground:AcrobotSwingup", "--video-every", "0", "--video-format", "html"],
     "Brax's HTML viewer shows Brax tasks only")])
def test_bad_video_flags_fail_before_compile(argv, message, capsys, tmp_path, monkeypatch):
    import shutil
    monkeypatch.setattr(shutil, "which", lambda name, *a, **k: None)  # a machine without ffmpeg
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)  # nor imageio-ffmpeg's
    with pytest.raises(SystemExit) as info:
        cli.main(argv + ["--method", "ppo", "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err
    assert info.value.code == 2 and message in err and len(err.strip().splitlines()) == 1, err
    assert not os.path.exists(tmp_path / "run" / "config.json")


def test_a_budget_that_rounds_far_from_the_ask_is_told():
    """Each eval takes whole updates: 10M steps in 20 evals of one 327,680-step update is
    6.6M, and the note names the num_evals that takes nearly all of it; 20M is within 5%."""
    from agpo_jax.config import TrainConfig
    from agpo_jax.presets import preset
    from agpo_jax.runs import steps_note

    config = lambda steps: TrainConfig(**{**preset("halfcheetah"), "env": "halfcheetah",
                                          "total_steps": steps})
    assert steps_note(config(20_000_000)) is None
    assert steps_note(config(10_000_000)) == (
        "note: this run takes 6,553,600 env steps of the 10,000,000 asked (20 evals x 1 "
        "update(s) x 327,680 steps); --num-evals 30 takes 9,830,400")
    assert "--num-evals 6 takes 1,966,080" in steps_note(config(2_000_000))
