"""A training run in its folder: config.json, metrics.csv, checkpoints, plots, videos.

    options = RunOptions(out="runs/hopper", seeds=5)
    group = prepare(options, config, fail=print_and_exit)  # every check, before any compile
    with Interrupts() as interrupts:
        result = train(options, config, group, interrupts)

`train` builds the method's trainer, restores the run's checkpoint (before compiling),
drives agpo_jax.loop, and writes a row of metrics.csv per eval. The command line
(agpo_jax/cli.py) and `agpo_jax.train` (agpo_jax/api.py) both run through here.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
from typing import Any, Dict, List, Optional


@dataclasses.dataclass
class RunOptions:
    """How to run, as opposed to what (the TrainConfig); the CLI's run flags."""

    out: str
    seeds: int = 1
    resume: bool = False
    overwrite: bool = False
    devices: int = 1
    shard: str = "env"  # with devices > 1: split the env batch, or the seeds
    tensorboard: bool = False
    no_plot: bool = False
    quiet: bool = False
    checkpoint_every: int = 1
    no_checkpoint: bool = False
    stop_after: Optional[int] = None
    eval_batch: Optional[int] = None  # 0: config.eval_batch; None: auto_batch's
    video_every: Optional[int] = None
    video_format: str = "mp4"


def prepare(options: RunOptions, config, fail, evals_saved: Optional[int] = None) -> int:
    """Every check that bad input can fail, then the run folder made ready. `fail(message)`
    must not return. Returns the eval batch."""
    from agpo_jax import parallel

    group = check_batching(options, config, evals_saved, fail)
    check_video(options, config, fail)
    try:
        parallel.check_layout(options.devices, options.shard, config.ppo.num_envs, options.seeds)
    except ValueError as error:
        fail(str(error))
    prepare_out(options.out, options, fail)
    return group


# Training diagnostics kept in metrics.csv beside the returns (their mean over seeds), where
# the method reports them: what the rollouts earned, whether they found the reward, the
# bonus and its two factors, exploration, and the guard.
DIAGNOSTICS = ("train/env_reward", "train/rewarded_episode_share", "train/episode_return",
               "train/entropy", "bonus/mean", "bonus/std", "bonus/on_rewarded_steps",
               "bonus/off_rewarded_steps", "agpo/quality_mean", "agpo/demo_likeness_mean",
               "agpo/quality/on_rewarded_steps", "agpo/quality/off_rewarded_steps",
               "agpo/demo_likeness/on_rewarded_steps", "agpo/demo_likeness/off_rewarded_steps",
               "detector/refits", "guard/nonfinite_share")


class RunLog:
    """metrics.csv (one row per eval), the plot, and optional TensorBoard events."""

    def __init__(self, out: str, seeds: int, rows: Optional[List[Dict[str, Any]]] = None,
                 tensorboard: bool = False):
        self.out, self.seeds = out, seeds
        self.rows = list(rows or [])
        self.writer = None
        if tensorboard:
            from tensorboardX import SummaryWriter
            self.writer = SummaryWriter(os.path.join(out, "tensorboard"))

    def columns(self) -> List[str]:
        per_seed = [f"{name}_seed{s}" for name in ("return", "task_return") for s in range(self.seeds)]
        return ["step", "wall_time", "return_mean", "task_return_mean"] + per_seed + list(DIAGNOSTICS)

    def add(self, metrics: Dict[str, Any], wall_time: float) -> Dict[str, Any]:
        import numpy as np

        ret = np.asarray(metrics["eval/episode_return"]).reshape(-1)
        task = np.asarray(metrics["eval/task_return"]).reshape(-1)
        row = {"step": int(np.asarray(metrics["env_steps"]).reshape(-1)[0]),
               "wall_time": round(wall_time, 3), "return_mean": float(ret.mean()),
               "task_return_mean": float(task.mean())}
        row.update({f"return_seed{s}": float(v) for s, v in enumerate(ret)})
        row.update({f"task_return_seed{s}": float(v) for s, v in enumerate(task)})
        row.update({name: float(np.nanmean(np.asarray(metrics[name]))) for name in DIAGNOSTICS
                    if name in metrics and np.isfinite(np.asarray(metrics[name])).any()})
        self.rows.append(row)
        if self.writer is not None:
            for key, value in metrics.items():
                self.writer.add_scalar(key, float(np.mean(np.asarray(value))), row["step"])
            self.writer.flush()
        self.write_csv()
        return row

    def write_csv(self) -> None:
        path = os.path.join(self.out, "metrics.csv")
        tmp = path + ".tmp"
        with open(tmp, "w") as f:
            f.write(",".join(self.columns()) + "\n")
            for row in self.rows:
                f.write(",".join(str(row.get(c, "")) for c in self.columns()) + "\n")
        os.replace(tmp, path)

    def plot(self, title: str, sources=None) -> Optional[str]:
        """The eval return's mean ± std over seeds; `sources` (the demo sources' mean
        returns) as horizontal lines, as the paper's Fig. 5 draws them."""
        try:
            import matplotlib
            matplotlib.use("Agg")
            import matplotlib.pyplot as plt
        except ImportError:
            print("matplotlib is not installed: skipping the learning-curve PNG", file=sys.stderr)
            return None
        import numpy as np

        steps = np.array([r["step"] for r in self.rows])
        returns = np.array([[r[f"task_return_seed{s}"] for s in range(self.seeds)] for r in self.rows])
        fig, ax = plt.subplots(figsize=(6, 4))
        mean, std = returns.mean(1), returns.std(1)
        ax.plot(steps, mean, label=f"mean of {self.seeds} seed(s)")
        ax.fill_between(steps, mean - std, mean + std, alpha=0.25)
        for s, value in enumerate(sources if sources is not None else []):
            if np.isfinite(value):
                ax.axhline(value, ls="--", lw=0.8, color=f"C{s + 1}", label=f"demo Source {s + 1}")
        ax.set_xlabel("env steps")
        ax.set_ylabel("eval task return")
        ax.set_title(title)
        ax.legend()
        fig.tight_layout()
        path = os.path.join(self.out, "learning_curve.png")
        fig.savefig(path, dpi=100)
        plt.close(fig)
        return path


def summary(config, final_row: Dict[str, Any], seeds: int, demos) -> str:
    import numpy as np

    returns = np.array([final_row[f"task_return_seed{s}"] for s in range(seeds)])
    lines = [f"\n{'':24s}{'return':>12s}",
             f"{config.method + (' (' + config.agpo.detector + ')' if config.method == 'agpo' else ''):24s}"
             f"{returns.mean():>9.2f} ± {returns.std():.2f}  ({seeds} seed(s), "
             f"{final_row['step']:,} steps)"]
    if demos is not None:
        for s, value in enumerate(demos.source_returns()):
            lines.append(f"{'demo Source ' + str(s + 1):24s}{value:>9.2f}  "
                         f"({demos.source_counts()[s]} trajectories in the set)")
        lines.append(f"{'demo set (mean)':24s}{demos.mean_return():>9.2f}")
    return "\n".join(lines)


class RunStopped(Exception):
    """The run stopped before its end for a reason the user must see (one line), and exit code."""

    def __init__(self, message: str, code: int = 1):
        super().__init__(message)
        self.code = code


def resume_command(out: str) -> str:
    return f"python -m agpo_jax.train --out {out} --resume"


def load_saved_config(out: str, given: Dict[str, Any], seeds: Optional[int], fail):
    """The config and seed count of the run in `out`, for --resume; `fail` on a bad file."""
    from agpo_jax.config import TrainConfig

    path = os.path.join(out, "config.json")
    if not os.path.exists(path):
        fail(f"--resume: {path} does not exist; nothing to resume")
    try:
        with open(path) as f:
            saved = json.load(f)
        if not isinstance(saved, dict):
            raise ValueError("it is not a JSON object")
        saved_seeds = saved.pop("_seeds", 1)
        config = TrainConfig.from_dict(saved)
    except (ValueError, TypeError) as error:  # JSONDecodeError is a ValueError
        fail(f"--resume: {path} is not a config this version can read ({error}); "
             f"start a new run in another --out")
    clash = {k: v for k, v in given.items() if config.get(k) != v}
    if seeds is not None and seeds != saved_seeds:
        clash["seeds"] = seeds
    if clash:
        fail(f"--resume: flags differ from the saved run's config ({clash}); "
             f"resume with no config flags, or use a new --out")
    return config, saved_seeds


def check_video(options, config, fail) -> None:
    if options.video_every is None:
        return
    if options.video_every < 0:
        fail(f"--video-every {options.video_every}: give 0 (the last eval only) or more")
    from agpo_jax import video
    try:
        video.check(os.path.join(options.out, "videos", f"eval.{options.video_format}"), config.env)
    except video.VideoError as error:
        fail(str(error).replace("--video ", "--video-format ", 1))


def video_due(options, done: int, num_evals: int) -> bool:
    every = options.video_every
    return every is not None and (done == num_evals or (every > 0 and done % every == 0))


def write_video(options, env, snapshot, number: int, recorder) -> str:
    """One episode of seed 0's policy at eval `number`, as OUT/videos/eval_NNN.FORMAT."""
    import jax

    from agpo_jax import video
    params = jax.tree.map(lambda x: x[0], (snapshot.policy_params, snapshot.obs_stats))
    episode = recorder(params, jax.random.PRNGKey(number))
    path = os.path.join(options.out, "videos", f"eval_{number:03d}.{options.video_format}")
    return video.write(path, env, episode)


def prepare_out(out: str, options, fail) -> None:
    """Refuses to write over another run, and an --out that cannot be written."""
    held = [n for n in ("config.json", "metrics.csv") if os.path.exists(os.path.join(out, n))]
    if held and not (options.resume or options.overwrite):
        fail(f"{out} already holds a run ({', '.join(held)}); pass --resume to continue it, "
             f"--overwrite to replace it, or choose another --out")
    try:
        os.makedirs(out, exist_ok=True)
        probe = os.path.join(out, ".write-test")
        with open(probe, "w"):
            pass
        os.remove(probe)
    except OSError as error:
        fail(f"--out {out}: cannot write there ({error.strerror or error})")
    if options.overwrite and not options.resume:
        import shutil
        for name in ("checkpoints", "tensorboard"):
            shutil.rmtree(os.path.join(out, name), ignore_errors=True)
        for name in ("metrics.csv", "learning_curve.png"):
            if os.path.exists(os.path.join(out, name)):
                os.remove(os.path.join(out, name))


def auto_batch(config, *counts: Optional[int]) -> int:
    """The eval batch where none is given. One eval a call on a CPU, where an eval's steps
    cost what their envs do. On a GPU, where an eval's 1,000 sequential steps of 128 envs
    take nearly as long as a rollout's of 2,048 (halfcheetah: 12.7 s an eval against 4 s an
    update, experiments/results/bench_train.md), loop.default_batch's batch under a budget:
    up to a fifth of the evals, so that a killed run loses little; it divides the other
    `counts` (evals already saved, --stop-after) too."""
    import math

    import jax

    from agpo_jax import loop

    if jax.default_backend() == "cpu":
        return 1
    cap = loop.default_batch(config, time_budget=math.inf)
    return max(d for d in range(1, cap + 1) if all(c % d == 0 for c in counts if c))


def check_batching(options, config, evals_saved, fail) -> int:
    if options.eval_batch is None:
        group = auto_batch(config, config.num_evals, evals_saved, options.stop_after)
    else:
        group = options.eval_batch or config.eval_batch
    if (options.eval_batch or 0) < 0 or config.num_evals % group:
        fail(f"--eval-batch {options.eval_batch}: give a divisor of num_evals "
             f"({config.num_evals}), or 0 for config.eval_batch ({config.eval_batch})")
    if options.stop_after is not None and (options.stop_after < 1 or options.stop_after % group):
        fail(f"--stop-after {options.stop_after}: give a positive multiple of the eval batch ({group})")
    if evals_saved and evals_saved % group:
        fail(f"--resume: the run has {evals_saved} of {config.num_evals} evals done; "
             f"give an --eval-batch that divides both (not {group})")
    return group


class Interrupts:
    """Ctrl-C stops the run at once, except while a checkpoint is written: then right after."""

    def __init__(self):
        self.saving, self.pending, self.previous = False, False, None

    def __enter__(self):
        import signal
        import threading
        if threading.current_thread() is threading.main_thread():
            self.previous = signal.signal(signal.SIGINT, self._handle)
        return self

    def __exit__(self, *exc):
        import signal
        if self.previous is not None:
            signal.signal(signal.SIGINT, self.previous)

    def _handle(self, signum, frame):
        if self.saving:
            self.pending = True
        else:
            raise KeyboardInterrupt

    def save(self, fn, *args):
        self.saving = True
        try:
            fn(*args)
        finally:
            self.saving = False
        if self.pending:
            raise KeyboardInterrupt


def make_recorder(env, trainer, config):
    from agpo_jax import video
    from agpo_jax.trainer import episode_length

    return video.recorder(env, lambda p, obs, _: trainer.policy(*p)(obs),
                          episode_length(config, env))


def write_config(out: str, config, seeds: int) -> None:
    """config.json: the config's groups and the seed count, written atomically."""
    path = os.path.join(out, "config.json")
    with open(path + ".tmp", "w") as f:
        json.dump(dict(config.to_dict(), _seeds=seeds), f, indent=2, sort_keys=True)
    os.replace(path + ".tmp", path)


def _start(options: RunOptions, config, trainer, group: int, saver):
    """agpo_jax.loop.start over the run's seeds and devices; a checkpoint that does not
    restore stops the run in one line."""
    import jax

    from agpo_jax import checkpoint, loop, parallel

    keys = jax.random.split(jax.random.PRNGKey(config.seed), options.seeds)
    mesh = parallel.make_mesh(options.devices)
    try:
        return loop.start(trainer, keys, parallel.replicate(config.hparams(), mesh),
                          num_evals=config.num_evals, eval_batch=group, checkpointer=saver,
                          resume=options.resume,
                          place=lambda s: parallel.place_state(s, mesh, options.shard),
                          report=lambda message: print(message, file=sys.stderr))
    except checkpoint.CheckpointError as error:
        raise RunStopped(str(error)) from None


def steps_note(config) -> Optional[str]:
    """A line when the run takes more than 5% fewer or more env steps than total_steps asks:
    each of num_evals evals takes whole updates, so the total rounds to num_evals x updates
    per eval x steps per update. Names the num_evals that comes nearest from below."""
    asked, taken = config.total_steps, config.num_evals * config.steps_per_eval
    if abs(taken - asked) <= 0.05 * asked:
        return None
    updates = max(1, asked // config.steps_per_update)
    evals = updates // config.updates_per_eval if updates >= config.num_evals else updates
    hint = (f"; --num-evals {evals} takes {evals * config.updates_per_eval * config.steps_per_update:,}"
            if evals != config.num_evals else "")
    return (f"note: this run takes {taken:,} env steps of the {asked:,} asked ({config.num_evals} "
            f"evals x {config.updates_per_eval} update(s) x {config.steps_per_update:,} steps){hint}")


def train(options: RunOptions, config, group: int, interrupts: Interrupts,
          on_eval=None) -> Dict[str, Any]:
    """Builds, restores (before compiling), compiles, then runs agpo_jax.loop and saves.
    `on_eval(step, metrics)` gets each eval's metrics, leaves [seeds]."""
    from tqdm import tqdm

    from agpo_jax import envs, loop
    from agpo_jax.demos import resolve_demos
    from agpo_jax.methods import build

    out = options.out
    note = steps_note(config)
    if note:
        print(note)
    env = envs.make(config.env)
    demos = resolve_demos(config, env.observation_size, env.action_size) if config.uses_demos else None
    write_config(out, config, options.seeds)
    trainer = build(config, env=env, demos=demos)
    saver = loop.Checkpointer(os.path.join(out, "checkpoints"), every=options.checkpoint_every,
                              save_fn=interrupts.save)
    program = _start(options, config, trainer, group, saver)
    rows = program.meta.get("rows", [])
    if program.done:
        print(f"resumed {out} at eval {program.done}/{config.num_evals} ({rows[-1]['step']:,} steps)")
    log = RunLog(out, options.seeds, rows, options.tensorboard)
    print(f"{config.method} on {config.env}: {options.seeds} seed(s), {config.num_evals} evals x "
          f"{config.steps_per_eval:,} steps; compile {program.compile_s:.1f}s")
    bar = tqdm(total=config.num_evals, initial=program.done, disable=options.quiet, unit="eval",
               dynamic_ncols=True)
    recorder = None  # compiled at the first video

    def each_eval(evaluation: loop.Eval) -> None:
        nonlocal recorder
        row = log.add(evaluation.metrics, evaluation.train_s)
        if on_eval is not None:
            on_eval(row["step"], evaluation.metrics)
        if video_due(options, evaluation.number, config.num_evals):
            recorder = recorder or make_recorder(env, trainer, config)
            path = write_video(options, env, evaluation.snapshot, evaluation.number, recorder)
            bar.write(f"video: {path}")
        sps = options.seeds * config.steps_per_eval * evaluation.number / max(evaluation.train_s, 1e-9)
        bar.set_postfix_str(f"{sps:,.0f} steps/s, eval {row['task_return_mean']:.2f}")
        bar.update(1)

    to_save = lambda: ({"rows": log.rows, "config": config.to_dict(), "seeds": options.seeds}, None)
    try:
        ran = loop.run(program, on_eval=each_eval, checkpointer=None if options.no_checkpoint else saver,
                       to_save=to_save, stop_after=options.stop_after)
    except loop.Diverged as error:
        raise RunStopped(f"{error}; " + (f"checkpoint {error.kept} is kept" if error.kept
                                         else "no checkpoint was saved")) from None
    finally:
        bar.close()
    report(options, config, log, demos, ran, program.compile_s)
    return {"config": config, "rows": log.rows, "compile_time": program.compile_s,
            "train_time": ran.train_s, "state": ran.state, "trainer": trainer}


def report(options: RunOptions, config, log: RunLog, demos, ran, compile_s: float) -> None:
    """The run's last lines: how to go on, or its speed, returns and outputs (and the plot)."""
    out = options.out
    if not ran.complete:
        print(f"stopped after eval {ran.done}/{config.num_evals}; continue with: {resume_command(out)}")
        return
    total_steps = options.seeds * config.num_evals * config.steps_per_eval
    print(f"compile {compile_s:.1f}s, train {ran.train_s:.1f}s "
          f"({total_steps / max(ran.train_s, 1e-9):,.0f} env steps/s over all seeds)")
    written = ["config.json", "metrics.csv"]
    sources = demos.source_returns() if demos is not None else None
    if not options.no_plot and log.rows and log.plot(f"{config.method} on {config.env}", sources):
        written.append("learning_curve.png")
    if log.rows:
        print(summary(config, log.rows[-1], options.seeds, demos))
    written += ["checkpoints/"] * (not options.no_checkpoint) + ["tensorboard/"] * options.tensorboard
    print(f"outputs in {out}/: {', '.join(written)}")
    if not options.no_checkpoint:
        picture = f" --picture {os.path.join(out, 'paths.png')}" if config.env.startswith("maze") else ""
        print(f"watch the policy: python -m agpo_jax.play {out}{picture}")
