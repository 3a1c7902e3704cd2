"""What a user's mistake, a signal, a damaged file or diverged numbers do to a run.

Each case must end in one line and a non-zero exit (or resume to the same state),
never in a traceback, a silent overwrite or a NaN saved to disk.
"""

import json
import os
import signal
import subprocess
import sys
import time

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from agpo_jax import checkpoint, envs
from agpo_jax import cli
from agpo_jax.config import TrainConfig
from agpo_jax.envs.base import Env, State
from conftest import xla_env

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TINY = ["--env", "maze", "--num-envs", "8", "--batch-size", "8", "--num-minibatches", "2",
        "--unroll-length", "5", "--update-epochs", "1", "--num-evals", "3", "--num-eval-envs", "2",
        "--steps", "480", "--n-trees", "5", "--buffer-size", "64", "--buffer-insert", "16",
        "--policy-hidden", "8", "--value-hidden", "8", "--quiet", "--no-plot"]
# A probe whose eval return moves with every update (reward -|a - target|^2).
PROBE = ["--env", "probe_target", "--method", "ppo", "--num-envs", "16", "--batch-size", "16",
         "--num-minibatches", "2", "--unroll-length", "4", "--update-epochs", "2",
         "--num-eval-envs", "8", "--learning-rate", "0.01", "--policy-hidden", "8",
         "--value-hidden", "8", "--quiet", "--no-plot"]


class LateReward(Env):
    """Counts steps; from step `start` on the reward is `value` and the observation `obs`.

    With value 1e30 the value loss overflows once such steps reach an update; with obs
    NaN the step is what diverged physics looks like."""

    observation_size, action_size = 1, 1

    def __init__(self, start=12, value=0.0, obs=0.0, length=40):
        self.start, self.value, self.late_obs, self.episode_length = start, value, obs, length

    def reset(self, key):
        zero = jnp.zeros(())
        return State(physics=jnp.zeros((), jnp.int32), obs=jnp.zeros(1), reward=zero,
                     done=zero, metrics={"task_reward": zero})

    def step(self, state, action):
        t = state.physics + 1
        late = t >= self.start
        reward = jnp.where(late, self.value, -jnp.sum(action ** 2))
        obs = jnp.where(late, self.late_obs, t / 40.0) * jnp.ones(1)
        return state.replace(physics=t, obs=obs, reward=reward, done=jnp.zeros(()),
                             metrics={"task_reward": reward})


envs.register("test_late_overflow", lambda **kw: LateReward(value=1e30))
envs.register("test_late_nan_obs", lambda **kw: LateReward(obs=float("nan")))
LATE = ["--method", "ppo", "--num-envs", "4", "--batch-size", "4", "--num-minibatches", "1",
        "--unroll-length", "4", "--update-epochs", "1", "--num-evals", "6", "--num-eval-envs", "2",
        "--steps", "96", "--policy-hidden", "4", "--value-hidden", "4", "--quiet", "--no-plot"]


def leaves(out):
    return checkpoint.load_leaves(os.path.join(out, "checkpoints"))


def assert_same_leaves(a, b):
    """Leaf by leaf: the same structure, dtypes, shapes and values (NaN equals NaN)."""
    chex.assert_trees_all_equal(a, b, strict=True)


def fails_with(argv, message, capsys, code=2):
    with pytest.raises(SystemExit) as exit_info:
        cli.main(argv)
    err = capsys.readouterr().err
    assert exit_info.value.code == code, err
    assert message in err, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    return err


# ---- bad coefficients, flags and folders: one line, before any compile ----

@pytest.mark.parametrize("flag, value", [
    ("--bonus-scale", "nan"), ("--entropy-cost", "nan"), ("--value-cost", "nan"),
    ("--learning-rate", "inf"), ("--clip-epsilon", "inf"), ("--reward-scaling", "inf"),
    ("--policy-init-scale", "inf"), ("--adam-eps", "inf"), ("--discounting", "nan")])
def test_non_finite_coefficients_are_refused(flag, value, capsys, tmp_path):
    field = flag[2:].replace("-", "_")
    fails_with(TINY + [flag, value, "--out", str(tmp_path / "r")],
               f"config field '{field}': must be a finite number", capsys)
    assert not os.path.exists(tmp_path / "r")


def test_demo_flags_on_a_method_without_demos_are_refused(capsys, tmp_path):
    fails_with(TINY + ["--method", "ppo", "--demo-mix", "demo2", "--out", str(tmp_path / "a")],
               "method 'ppo' learns from no demonstrations", capsys)
    fails_with(TINY + ["--method", "rnd", "--demos", "x.npz", "--out", str(tmp_path / "b")],
               "method 'rnd' learns from no demonstrations", capsys)


def test_a_used_out_is_refused_unless_overwrite(tmp_path, capsys):
    out = str(tmp_path / "run")
    cli.run(TINY + ["--out", out, "--no-checkpoint"])
    assert "checkpoints/" not in capsys.readouterr().out  # the summary lists what exists
    with open(os.path.join(out, "metrics.csv")) as f:
        before = f.read()
    fails_with(TINY + ["--out", out, "--seed", "1"], "already holds a run", capsys)
    with open(os.path.join(out, "metrics.csv")) as f:
        assert f.read() == before  # nothing was touched
    cli.run(TINY + ["--out", out, "--seed", "1", "--overwrite"])
    with open(os.path.join(out, "config.json")) as f:
        assert json.load(f)["seed"] == 1


def test_unwritable_out_and_bad_saved_config(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    fails_with(TINY + ["--out", str(blocker / "run")], "cannot write there", capsys)
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text("{not json")
    fails_with(["--out", str(run), "--resume"], "is not a config this version can read", capsys)
    (run / "config.json").write_text(json.dumps({"num_envs": 8, "nope": 1}))
    fails_with(["--out", str(run), "--resume"], "unknown config field(s): nope", capsys)
    (run / "config.json").write_text("[1, 2]")
    fails_with(["--out", str(run), "--resume"], "not a JSON object", capsys)


def test_resume_flags_that_differ_are_refused(tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    config = cli.resolve_config(cli.build_parser().parse_args(TINY))[0]
    (out / "config.json").write_text(json.dumps(dict(config.to_dict(), _seeds=2)))
    out = str(out)
    fails_with(["--out", out, "--resume", "--seeds", "1"], "({'seeds': 1})", capsys)
    fails_with(["--out", out, "--resume", "--num-envs", "16"], "'num_envs': 16", capsys)


def test_resume_without_a_checkpoint_says_it_starts_over(tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    config = cli.resolve_config(cli.build_parser().parse_args(TINY))[0]
    (out / "config.json").write_text(json.dumps(dict(config.to_dict(), _seeds=1)))
    cli.run(["--out", str(out), "--resume", "--quiet", "--no-plot"])
    captured = capsys.readouterr()
    assert "holds no checkpoint; starting the run from the beginning" in captured.err
    assert checkpoint.latest_step(str(out / "checkpoints")) == 3


# ---- damaged checkpoints ----

def _truncate_largest_file(folder):
    files = [os.path.join(d, f) for d, _, fs in os.walk(folder) for f in fs]
    path = max(files, key=os.path.getsize)
    with open(path, "r+b") as f:
        f.truncate(os.path.getsize(path) // 3)
    return path


def test_a_damaged_latest_checkpoint_falls_back_to_the_previous(tmp_path, capsys):
    whole, parts = str(tmp_path / "whole"), str(tmp_path / "parts")
    cli.run(PROBE + ["--num-evals", "3", "--steps", "192", "--out", whole])
    cli.run(PROBE + ["--num-evals", "3", "--steps", "192", "--out", parts, "--stop-after", "2"])
    _truncate_largest_file(os.path.join(parts, "checkpoints", "2"))
    capsys.readouterr()
    cli.run(["--out", parts, "--resume", "--quiet", "--no-plot"])
    err = capsys.readouterr().err
    assert "checkpoint 2 in" in err and "trying the one before it" in err
    assert len([l for l in err.splitlines() if "checkpoint" in l]) == 1, err
    assert_same_leaves(leaves(whole), leaves(parts))
    assert os.path.isdir(os.path.join(parts, "checkpoints", "2.damaged"))  # kept aside, not lost


def test_no_checkpoint_restoring_is_one_line(tmp_path, capsys):
    out = str(tmp_path / "run")
    cli.run(PROBE + ["--num-evals", "2", "--steps", "128", "--out", out, "--stop-after", "1"])
    _truncate_largest_file(os.path.join(out, "checkpoints", "1"))
    err = fails_with(["--out", out, "--resume", "--quiet"], "no checkpoint restores", capsys, code=1)
    assert err.startswith("error: ")


# ---- non-finite numbers in the compiled loop ----

def test_an_overflowing_loss_stops_the_run_with_the_last_finite_checkpoint(tmp_path, capsys):
    out = str(tmp_path / "run")
    err = fails_with(LATE + ["--env", "test_late_overflow", "--out", out],
                     "non-finite value loss at update 1", capsys, code=1)
    # Step 12 of each env comes in update 1 (the warm-up unroll took steps 1-4).
    assert "(during eval 2); checkpoint 1 is kept" in err
    assert checkpoint.latest_step(os.path.join(out, "checkpoints")) == 1
    for leaf in leaves(out):
        assert leaf is None or leaf.dtype.kind != "f" or np.isfinite(leaf).all()


def test_nan_observations_never_reach_the_state_and_stop_the_run(tmp_path, capsys):
    from agpo_jax.trainer import make_train
    # In the program: the steps are counted, the episode restarts, nothing NaN is kept.
    config = TrainConfig(env="test_late_nan_obs", method="ppo", num_envs=4, batch_size=4,
                         num_minibatches=1, unroll_length=4, update_epochs=1, num_evals=6,
                         num_eval_envs=2, total_steps=96, policy_hidden=(4,), value_hidden=(4,))
    trainer = make_train(config, envs.make("test_late_nan_obs"))
    state, metrics = jax.jit(trainer.train)(jax.random.PRNGKey(0), config.hparams())
    share = np.asarray(metrics["guard/nonfinite_share"])
    # Each env's step 12 of an episode is NaN: updates 1 and 4 (the warm-up took steps 1-4).
    np.testing.assert_allclose(share, [0, 0.25, 0, 0, 0.25, 0])
    assert not np.asarray(metrics["guard/fault"]).any()
    for leaf in jax.tree.leaves(state):
        assert not jnp.issubdtype(leaf.dtype, jnp.floating) or bool(jnp.isfinite(leaf).all())
    # Through the CLI: a chunk with more than 1% such steps stops the run, state kept finite.
    out = str(tmp_path / "run")
    err = fails_with(LATE + ["--env", "test_late_nan_obs", "--out", out],
                     "the physics went non-finite in", capsys, code=1)
    assert "(during eval 2); checkpoint 1 is kept" in err
    for leaf in leaves(out):
        assert leaf is None or leaf.dtype.kind != "f" or np.isfinite(leaf).all()


# ---- resume: every leaf, every bonus ----

@pytest.mark.parametrize("method", ["agpo", "pofd", "rnd"])
def test_resume_restores_every_part_of_the_state(method, tmp_path):
    """The optimiser, the normaliser and the bonus's own state all carry over: a run
    stopped after one eval and resumed ends bit-identical to one that ran through."""
    whole, parts = str(tmp_path / "whole"), str(tmp_path / "parts")
    argv = TINY + ["--method", method]
    cli.run(argv + ["--out", whole])
    cli.run(argv + ["--out", parts, "--stop-after", "1"])
    stopped = leaves(parts)
    cli.run(["--out", parts, "--resume", "--quiet", "--no-plot"])
    a, b = leaves(whole), leaves(parts)
    assert_same_leaves(a, b)
    # The comparison can fail: the state moved between the stop and the end.
    moved = [i for i, (x, y) in enumerate(zip(stopped, b))
             if x is not None and not np.array_equal(x, y)]
    assert len(moved) > len(b) // 2, (len(moved), len(b))


def test_a_resumed_run_lowers_the_program_of_the_run_it_continues(tmp_path):
    """Same shapes, dtypes and weak types before the compile, fresh or restored: the key
    under which JAX's persistent compilation cache finds a run's program again."""
    from agpo_jax import loop, methods
    config = TrainConfig(env="maze", method="agpo", num_envs=8, batch_size=8, num_minibatches=2,
                         unroll_length=5, update_epochs=1, num_evals=2, num_eval_envs=2,
                         total_steps=160, n_trees=5, buffer_size=64, buffer_insert=16,
                         policy_hidden=(8,), value_hidden=(8,))
    trainer, hparams = methods.build(config), config.hparams()
    keys = jax.random.split(jax.random.PRNGKey(0), 2)
    saver = loop.Checkpointer(str(tmp_path / "checkpoints"))
    abstract = lambda state: jax.tree.map(
        lambda x: (x.shape, x.dtype, x.weak_type), jax.eval_shape(lambda s: s, state))
    fresh = loop.start(trainer, keys, hparams, num_evals=2, checkpointer=saver)
    before = abstract(fresh.state)
    loop.run(fresh, checkpointer=saver, stop_after=1)
    restored = loop.start(trainer, keys, hparams, num_evals=2, checkpointer=saver)
    assert restored.done == 1
    assert abstract(restored.state) == before
    # Saved at its end, a run restores without compiling its step, and runs no call.
    loop.run(restored, checkpointer=saver)
    ended = loop.start(trainer, keys, hparams, num_evals=2, checkpointer=saver)
    assert ended.done == 2 and ended.call is None
    ran = loop.run(ended, checkpointer=saver)
    assert ran.complete and ran.done == 2
    # Without the env states, it makes no fresh episodes either (no env reset is run).
    compact = loop.Checkpointer(str(tmp_path / "compact"), env_states=False)
    loop.run(loop.start(trainer, keys, hparams, num_evals=2, checkpointer=compact),
             checkpointer=compact)
    ended = loop.start(trainer, keys, hparams, num_evals=2, checkpointer=compact)
    assert ended.done == 2 and ended.call is None
    assert all(x.size == 0 for f in loop.ENV_FIELDS for x in jax.tree.leaves(getattr(ended.state, f)))
    assert loop.run(ended, checkpointer=compact).complete


def _wait_for_checkpoint(proc, folder, timeout=240):
    start = time.time()
    while time.time() - start < timeout:
        if checkpoint.all_steps(folder):
            return True
        if proc.poll() is not None:
            return False
        time.sleep(0.05)
    return False


SIGNAL_RUN = PROBE + ["--num-evals", "40", "--steps", "81920", "--checkpoint-every", "1"]


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGKILL, signal.SIGINT])
def test_a_signalled_run_resumes_bit_identical(signum, tmp_path):
    whole, parts = str(tmp_path / "whole"), str(tmp_path / "parts")
    env = xla_env(JAX_PLATFORMS="cpu")
    command = [sys.executable, "-m", "agpo_jax.train"]
    subprocess.run(command + SIGNAL_RUN + ["--out", whole], check=True, env=env, cwd=ROOT,
                   capture_output=True, timeout=600)
    proc = subprocess.Popen(command + SIGNAL_RUN + ["--out", parts], env=env, cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert _wait_for_checkpoint(proc, os.path.join(parts, "checkpoints"))
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=120)
    stopped_at = checkpoint.latest_step(os.path.join(parts, "checkpoints"))
    assert stopped_at < 40, "the run ended before the signal: nothing was tested"
    if signum == signal.SIGINT:
        assert proc.returncode == 130 and "Traceback" not in err, err
        assert err.strip().splitlines()[-1].endswith(f"--out {parts} --resume"), err
    else:
        assert proc.returncode == -signal.SIGKILL
    subprocess.run(command + ["--out", parts, "--resume", "--quiet", "--no-plot"], check=True,
                   env=env, cwd=ROOT, capture_output=True, timeout=600)
    a = leaves(whole)
    returns = [r["task_return_mean"] for r in _rows(whole)]
    assert len(set(returns)) > 10  # the returns move: a real run
    assert_same_leaves(a, leaves(parts))
    assert [r["step"] for r in _rows(whole)] == [r["step"] for r in _rows(parts)]


def _rows(out):
    import csv
    with open(os.path.join(out, "metrics.csv")) as f:
        return [{k: float(v) for k, v in r.items() if v} for r in csv.DictReader(f)]


# ---- every kind of task through the CLI ----

def _any_task_argv(task):
    """A few PPO updates (no demos ship for these tasks) at the smallest sizes."""
    return ["--env", task, "--method", "ppo", "--num-envs", "8", "--batch-size", "8",
            "--num-minibatches", "2", "--unroll-length", "4", "--update-epochs", "1",
            "--steps", "256", "--num-evals", "2", "--num-eval-envs", "2", "--episode-length", "20",
            "--policy-hidden", "8", "--value-hidden", "8", "--quiet", "--no-plot"]


def _assert_the_last_eval_was_drawn(out):
    from PIL import Image  # MuJoCo's renderer drew the last eval's episode
    with Image.open(os.path.join(out, "videos", "eval_002.gif")) as gif:
        # the first state, then each step until the episode ends (20 at most; a pole can fall)
        assert 2 <= gif.n_frames <= 21 and gif.size == (320, 240)
        assert np.asarray(gif.convert("RGB")).std() > 10


@pytest.mark.slow
def test_a_playground_task_by_name_trains_checkpoints_and_resumes(tmp_path):
    """MJX states hold zero-size arrays, which orbax will not write on their own. (The
    registered Playground tasks take the same class.)"""
    out = str(tmp_path / "run")
    cli.run(_any_task_argv("playground:AcrobotSwingup") + ["--out", out, "--stop-after", "1"])
    assert checkpoint.latest_step(os.path.join(out, "checkpoints")) == 1
    result = cli.run(["--out", out, "--resume", "--quiet", "--no-plot",
                      "--video-every", "0", "--video-format", "gif"])
    assert [r["step"] for r in result["rows"]] == [128 + 32, 256 + 32]
    assert checkpoint.latest_step(os.path.join(out, "checkpoints")) == 2
    _assert_the_last_eval_was_drawn(out)


@pytest.mark.slow
def test_a_brax_task_by_name_trains_and_its_checkpoint_restores(tmp_path):
    """brax:inverted_pendulum (a small model, so a quick MJX compile) for a few updates,
    then its checkpoint read back by load_policy: the whole train state, the MJX state's
    zero-size arrays included, without a second compile of the training (the Playground
    test above resumes one). The registered Brax tasks take the same class."""
    from agpo_jax.api import load_policy

    out = str(tmp_path / "run")
    result = cli.run(_any_task_argv("brax:inverted_pendulum") +
                     ["--out", out, "--video-every", "0", "--video-format", "gif"])
    assert [r["step"] for r in result["rows"]] == [128 + 32, 256 + 32]
    assert checkpoint.latest_step(os.path.join(out, "checkpoints")) == 2
    _assert_the_last_eval_was_drawn(out)
    env = envs.make("brax:inverted_pendulum")
    action = np.asarray(load_policy(out)(jnp.zeros((3, env.observation_size))))
    assert action.shape == (3, env.action_size) and np.isfinite(action).all()
    assert np.abs(action).max() <= 1


# ---- demo files ----

def _demo_file(path, **changes):
    from agpo_jax import demos
    pool = demos.shipped_pool("maze")
    arrays = dict(obs=pool.obs, action=pool.action, trajectory=pool.trajectory,
                  source=pool.source, returns=pool.returns, header=np.array(json.dumps(pool.header)))
    arrays.update(changes)
    np.savez(path, **arrays)
    return str(path)


def test_bad_demo_files_are_one_line_errors(tmp_path, capsys):
    from agpo_jax import demos
    pool = demos.shipped_pool("maze")
    source = pool.source.copy()
    source[pool.trajectory == 0] = 99
    mixed = pool.source.copy()
    mixed[1] = (mixed[1] + 1) % 4  # row 1 shares trajectory 0 with row 0
    cases = [
        (dict(returns=np.r_[pool.returns, 1.0, 2.0]), "2 of the 82 trajectories in 'returns' have no rows (first: trajectory 80)"),
        (dict(source=source), "source ids must be 0 .. k-1 with every source present; found 0, 1, 2, 3, 99"),
        (dict(source=mixed), "trajectory 0 mixes rows of several sources"),
        (dict(header=np.array("[1, 2]")), "the 'header' must be a JSON object, not list"),
        (dict(obs=pool.obs.astype(str)), "'obs' holds <U"),
    ]
    for i, (changes, message) in enumerate(cases):
        path = _demo_file(tmp_path / f"bad{i}.npz", **changes)
        with pytest.raises(demos.DemoError) as info:
            demos.load(path, 2, 2)
        assert message in str(info.value), (message, str(info.value))
        fails_with(TINY + ["--demos", path, "--out", str(tmp_path / f"run{i}")], message, capsys)
    text = tmp_path / "notes.npz"
    text.write_text("obs,action\n1,2\n")
    fails_with(TINY + ["--demos", str(text), "--out", str(tmp_path / "t")], "not an .npz archive",
               capsys)


def test_a_demo_mix_must_name_every_source(tmp_path, capsys):
    fails_with(TINY + ["--demo-mix", "5,5,5", "--out", str(tmp_path / "r")],
               "demo mix names 3 sources but the pool has 4: give a count for every source", capsys)


def test_unknown_brax_and_playground_names_are_one_line(capsys, tmp_path):
    fails_with(["--env", "brax:nope", "--method", "ppo"], "brax has no env 'nope'; it has: ant,",
               capsys)
    fails_with(["--env", "playground:Nope", "--method", "ppo"],
               "playground has no env 'Nope'; it has: AcrobotSwingup,", capsys)
    # AGPO, POfD and BC need demonstrations; none ship for these.
    fails_with(["--env", "brax:ant", "--method", "agpo", "--out", str(tmp_path / "r")],
               "no demonstrations ship for env 'brax:ant' yet; pass your own with --demos", capsys)


def test_a_script_whose_run_diverges_exits_with_one_line():
    """loop.run_or_exit (fig5, make_demos): the guard's message as the exit's, no traceback."""
    from agpo_jax import loop

    bad = {"guard/fault": np.array([[0, 2]]), "guard/fault_update": np.array([[0, 7]]),
           "guard/nonfinite_share": np.zeros((1, 2))}
    program = loop.Program(call=lambda state, hparams: (state, bad, {}), state={}, hparams=None,
                           eval_batch=1, num_evals=2, done=0, meta={}, extras=None, compile_s=0.0)
    with pytest.raises(SystemExit) as info:
        loop.run_or_exit(program)
    message = str(info.value.code)
    assert message.startswith("error: non-finite ") and "at update 7;" in message
    assert message.endswith("(during eval 1)")
    assert "\n" not in message
