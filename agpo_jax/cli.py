"""The command line: `python -m agpo_jax.train [flags]`.

With no flags it runs AGPO (isolation forest) on the maze with the shipped mixed
demos, on a CPU in a few minutes, and writes everything under runs/.

    python -m agpo_jax.train --env halfcheetah --method ppo --seeds 3 --out runs/hc
    python -m agpo_jax.train --out runs/hc --resume          # carry on a killed run
    python -m agpo_jax.train --help                          # every config field

Settings are layered: TrainConfig's defaults, then the task's preset
(agpo_jax/presets.py), then the flags given. Every field of TrainConfig is a
flag (`--bonus-scale 0.2`, `--policy-hidden 64,64`).
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import os
import sys
import time
from typing import Any, Dict, List, Optional

FIELD_HELP = {
    "total_steps": "env steps per seed (alias --steps)",
    "bonus_scale": "beta (AGPO), lambda (POfD), intrinsic coefficient (RND)",
    "demos": "path to a demo .npz; '' is the task's shipped pool",
    "demo_mix": "trajectories per source drawn from the demos, e.g. 5,5,5,5, or a Table 3 set demo1..demo5",
    "method": "ppo | ppo_bc | pofd | rnd | agpo",
    "detector": "iforest | ocsvm (AGPO's A_d and A_q)",
}


def _parse_value(field: dataclasses.Field, text: str):
    from agpo_jax.config import parse_field
    try:
        return parse_field(field.name, text)
    except ValueError as error:  # "name: expected ..." -> "--name: expected ..."
        raise argparse.ArgumentTypeError(f"--{field.name.replace('_', '-')}"
                                         f"{str(error)[len(field.name):]}") from None


class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows argparse defaults, except None: a config flag's help names the field's own
    default, and its argparse default None only means "not given"."""

    def _get_help_string(self, action):
        return action.help if action.default is None else super()._get_help_string(action)


class _Parser(argparse.ArgumentParser):
    """An error is one line (the usage of 60 flags would bury it), and exit code 2."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    from agpo_jax.config import TrainConfig

    parser = _Parser(
        prog="python -m agpo_jax.train", description=__doc__.split("\n\n")[0],
        formatter_class=_HelpFormatter)
    run = parser.add_argument_group("run")
    run.add_argument("--seeds", type=int, default=None,
                     help="seeds, vmapped in one program (default 1, or the resumed run's)")
    run.add_argument("--out", default=None,
                     help="output directory (default: runs/<env>_<method>_<time>)")
    run.add_argument("--resume", action="store_true", help="continue the run saved in --out")
    run.add_argument("--overwrite", action="store_true",
                     help="replace the run already in --out (its metrics and checkpoints)")
    run.add_argument("--devices", type=int, default=1,
                     help="local devices to spread the run over (jax.sharding)")
    run.add_argument("--shard", default="env", choices=("env", "seeds"),
                     help="with --devices > 1: split the env batch, or the seeds, over devices")
    run.add_argument("--tensorboard", action="store_true", help="also write TensorBoard events")
    run.add_argument("--no-plot", action="store_true", help="skip the learning-curve PNG")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.add_argument("--checkpoint-every", type=int, default=1, metavar="N",
                     help="save a checkpoint every N evals (and always after the last)")
    run.add_argument("--no-checkpoint", action="store_true",
                     help="write no checkpoints (a benchmark run that won't be resumed)")
    run.add_argument("--stop-after", type=int, default=None, metavar="N",
                     help="stop after N evals of this invocation (the run stays resumable)")
    run.add_argument("--eval-batch", type=int, default=1, metavar="N",
                     help="run N chunks, then their N evals in one batch (same numbers, fewer "
                          "sequential eval steps: faster on a GPU; the bar, the CSV and the "
                          "checkpoints move N evals at a time, and the N rows share the batch's "
                          "wall time). 0: config.eval_batch. N must divide num_evals")
    run.add_argument("--video-every", type=int, default=None, metavar="N",
                     help="MuJoCo tasks: render one episode of seed 0's policy after every N-th "
                          "eval and the last into OUT/videos/ (0: after the last only); off by default")
    run.add_argument("--video-format", default="mp4", choices=("mp4", "gif", "html"),
                     help="for --video-every: mp4 (needs ffmpeg), gif, or Brax's html viewer")
    fields = parser.add_argument_group("config fields (defaults before the task's preset)")
    for field in dataclasses.fields(TrainConfig):
        flags = ["--" + field.name.replace("_", "-")]
        if field.name == "total_steps":
            flags.append("--steps")
        fields.add_argument(*flags, dest=field.name, default=None,
                            type=lambda text, f=field: _parse_value(f, text),
                            help=f"{FIELD_HELP.get(field.name, '')} (default: {field.default!r})")
    return parser


def resolve_config(args: argparse.Namespace):
    """TrainConfig from defaults <- preset <- method defaults <- flags; raises ValueError
    naming a bad field."""
    from agpo_jax.config import METHOD_DEFAULTS, TrainConfig
    from agpo_jax.presets import preset

    given = {f.name: getattr(args, f.name) for f in dataclasses.fields(TrainConfig)
             if getattr(args, f.name) is not None}
    env = given.get("env", TrainConfig.env)
    values = dict(preset(env))
    values.update(METHOD_DEFAULTS.get(given.get("method", TrainConfig.method), {}))
    values.update(given)
    return TrainConfig(**{"env": env, **values}), given


# Training diagnostics kept in metrics.csv beside the returns (their mean over seeds), where
# the method reports them: what the rollouts earned, whether they found the reward, the
# bonus and its two factors, exploration, and the guard.
DIAGNOSTICS = ("train/env_reward", "train/rewarded_episode_share", "train/episode_return",
               "train/entropy", "bonus/mean", "bonus/std", "agpo/quality_mean",
               "agpo/demo_likeness_mean", "detector/refits", "guard/nonfinite_share")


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


def _summary(config, final_row: Dict[str, Any], seeds: int, demos) -> str:
    import numpy as np

    returns = np.array([final_row[f"task_return_seed{s}"] for s in range(seeds)])
    lines = [f"\n{'':24s}{'return':>12s}",
             f"{config.method + (' (' + config.detector + ')' if config.method == 'agpo' else ''):24s}"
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


def _load_saved_config(out: str, given: Dict[str, Any], seeds: Optional[int], fail):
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
    clash = {k: v for k, v in given.items() if getattr(config, k) != v}
    if seeds is not None and seeds != saved_seeds:
        clash["seeds"] = seeds
    if clash:
        fail(f"--resume: flags differ from the saved run's config ({clash}); "
             f"resume with no config flags, or use a new --out")
    return config, saved_seeds


def _check_video(args, config, fail) -> None:
    if getattr(args, "video_every", None) is None:
        return
    if args.video_every < 0:
        fail(f"--video-every {args.video_every}: give 0 (the last eval only) or more")
    from agpo_jax import video
    try:
        video.check(os.path.join(args.out, "videos", f"eval.{args.video_format}"), config.env)
    except video.VideoError as error:
        fail(str(error).replace("--video ", "--video-format ", 1))


def _video_due(args, done: int, num_evals: int) -> bool:
    every = getattr(args, "video_every", None)
    return every is not None and (done == num_evals or (every > 0 and done % every == 0))


def _write_video(args, env, snapshot, number: int, recorder) -> str:
    """One episode of seed 0's policy at eval `number`, as OUT/videos/eval_NNN.FORMAT."""
    import jax

    from agpo_jax import video
    params = jax.tree.map(lambda x: x[0], (snapshot.policy_params, snapshot.obs_stats))
    episode = recorder(params, jax.random.PRNGKey(number))
    path = os.path.join(args.out, "videos", f"eval_{number:03d}.{args.video_format}")
    return video.write(path, env, episode)


def _prepare_out(out: str, args, fail) -> None:
    """Refuses to write over another run, and an --out that cannot be written."""
    held = [n for n in ("config.json", "metrics.csv") if os.path.exists(os.path.join(out, n))]
    if held and not (args.resume or args.overwrite):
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
    if args.overwrite and not args.resume:
        import shutil
        for name in ("checkpoints", "tensorboard"):
            shutil.rmtree(os.path.join(out, name), ignore_errors=True)
        for name in ("metrics.csv", "learning_curve.png"):
            if os.path.exists(os.path.join(out, name)):
                os.remove(os.path.join(out, name))


def _check_batching(args, config, evals_saved, fail) -> int:
    group = args.eval_batch or config.eval_batch
    if args.eval_batch < 0 or config.num_evals % group:
        fail(f"--eval-batch {args.eval_batch}: give a divisor of num_evals "
             f"({config.num_evals}), or 0 for config.eval_batch ({config.eval_batch})")
    if args.stop_after is not None and (args.stop_after < 1 or args.stop_after % group):
        fail(f"--stop-after {args.stop_after}: give a positive multiple of the eval batch ({group})")
    if evals_saved and evals_saved % group:
        fail(f"--resume: the run has {evals_saved} of {config.num_evals} evals done; "
             f"give an --eval-batch that divides both (not {group})")
    return group


class _Interrupts:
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


def run(argv: Optional[List[str]] = None) -> Dict[str, Any]:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        config, given = resolve_config(args)
    except ValueError as error:
        parser.error(str(error))
    if args.seeds is not None and args.seeds < 1:
        parser.error("--seeds must be at least 1")
    if args.out is None:
        if args.resume:
            parser.error("--resume needs --out, the directory of the run to continue")
        args.out = os.path.join("runs", f"{config.env}_{config.method}_{time.strftime('%Y%m%d-%H%M%S')}")
    out, ckpt_dir = args.out, os.path.join(args.out, "checkpoints")
    from agpo_jax import checkpoint

    if args.resume:
        config, args.seeds = _load_saved_config(out, given, args.seeds, parser.error)
    args.seeds = args.seeds or 1
    evals_saved = checkpoint.latest_step(ckpt_dir) if args.resume else None
    group = _check_batching(args, config, evals_saved, parser.error)
    _check_video(args, config, parser.error)
    _prepare_out(out, args, parser.error)
    if args.resume and evals_saved is None:
        print(f"--resume: {ckpt_dir} holds no checkpoint; starting the run from the beginning",
              file=sys.stderr)

    # Everything below may be slow; all checks that can fail on bad input are done by now,
    # except the demo file and the checkpoint, which are read (and checked) before any compile.
    from agpo_jax import parallel
    try:
        parallel.check_layout(args.devices, args.shard, config.num_envs, args.seeds)
    except ValueError as error:
        parser.error(str(error))
    with _Interrupts() as interrupts:
        try:
            return _train(args, config, group, interrupts)
        except KeyboardInterrupt:
            if not args.quiet:
                print(file=sys.stderr)  # end the progress bar's line
            done = checkpoint.latest_step(ckpt_dir)
            where = (f"after eval {done}/{config.num_evals}" if done else "before its first checkpoint")
            raise RunStopped(f"interrupted {where}; continue with: {resume_command(out)}", 130) from None


def _recorder(env, trainer, config):
    from agpo_jax import video
    from agpo_jax.trainer import episode_length

    return video.recorder(env, lambda p, obs: trainer.policy(*p)(obs),
                          episode_length(config, env))


def _train(args, config, group: int, interrupts: _Interrupts, on_eval=None) -> Dict[str, Any]:
    """Builds, restores (before compiling), compiles, then runs agpo_jax.loop and saves.
    `on_eval(step, metrics)` gets each eval's metrics, leaves [seeds]."""
    import jax
    from tqdm import tqdm

    from agpo_jax import checkpoint, envs, loop, parallel
    from agpo_jax.demos import resolve_demos
    from agpo_jax.methods import build

    out, ckpt_dir = args.out, os.path.join(args.out, "checkpoints")
    env = envs.make(config.env)
    demos = resolve_demos(config, env.observation_size, env.action_size) if config.uses_demos else None
    saved_config = os.path.join(out, "config.json")
    with open(saved_config + ".tmp", "w") as f:
        json.dump(dict(config.to_dict(), _seeds=args.seeds), f, indent=2, sort_keys=True)
    os.replace(saved_config + ".tmp", saved_config)

    trainer = build(config, env=env, demos=demos)
    keys = jax.random.split(jax.random.PRNGKey(config.seed), args.seeds)
    mesh = parallel.make_mesh(args.devices)
    saver = loop.Checkpointer(ckpt_dir, every=args.checkpoint_every, save_fn=interrupts.save)
    try:
        program = loop.start(trainer, keys, parallel.replicate(config.hparams(), mesh),
                             num_evals=config.num_evals, eval_batch=group, checkpointer=saver, resume=args.resume,
                             place=lambda s: parallel.place_state(s, mesh, args.shard),
                             report=lambda message: print(message, file=sys.stderr))
    except checkpoint.CheckpointError as error:
        raise RunStopped(str(error)) from None
    rows = program.meta.get("rows", [])
    if program.done:
        print(f"resumed {out} at eval {program.done}/{config.num_evals} ({rows[-1]['step']:,} steps)")
    log = RunLog(out, args.seeds, rows, args.tensorboard)
    print(f"{config.method} on {config.env}: {args.seeds} seed(s), {config.num_evals} evals x "
          f"{config.steps_per_eval:,} steps; compile {program.compile_s:.1f}s")
    bar = tqdm(total=config.num_evals, initial=program.done, disable=args.quiet, unit="eval",
               dynamic_ncols=True)
    recorder = None  # compiled at the first video

    def each_eval(evaluation: loop.Eval) -> None:
        nonlocal recorder
        row = log.add(evaluation.metrics, evaluation.train_s)
        if on_eval is not None:
            on_eval(row["step"], evaluation.metrics)
        if _video_due(args, evaluation.number, config.num_evals):
            recorder = recorder or _recorder(env, trainer, config)
            path = _write_video(args, env, evaluation.snapshot, evaluation.number, recorder)
            bar.write(f"video: {path}")
        sps = args.seeds * config.steps_per_eval * evaluation.number / max(evaluation.train_s, 1e-9)
        bar.set_postfix_str(f"{sps:,.0f} steps/s, eval {row['task_return_mean']:.2f}")
        bar.update(1)

    to_save = lambda: ({"rows": log.rows, "config": config.to_dict(), "seeds": args.seeds}, None)
    try:
        ran = loop.run(program, on_eval=each_eval, checkpointer=None if args.no_checkpoint else saver,
                       to_save=to_save, stop_after=args.stop_after)
    except loop.Diverged as error:
        bar.close()
        raise RunStopped(f"{error}; " + (f"checkpoint {error.kept} is kept" if error.kept
                                         else "no checkpoint was saved")) from None
    state, train_time, compile_time = ran.state, ran.train_s, program.compile_s
    bar.close()
    result = {"config": config, "rows": log.rows, "compile_time": compile_time,
              "train_time": train_time, "state": state, "trainer": trainer}
    if not ran.complete:
        print(f"stopped after eval {ran.done}/{config.num_evals}; continue with: {resume_command(out)}")
        return result
    total_steps = args.seeds * config.num_evals * config.steps_per_eval
    print(f"compile {compile_time:.1f}s, train {train_time:.1f}s "
          f"({total_steps / max(train_time, 1e-9):,.0f} env steps/s over all seeds)")
    written = ["config.json", "metrics.csv"]
    sources = demos.source_returns() if demos is not None else None
    if not args.no_plot and log.rows and log.plot(f"{config.method} on {config.env}", sources):
        written.append("learning_curve.png")
    if log.rows:
        print(_summary(config, log.rows[-1], args.seeds, demos))
    written += ["checkpoints/"] * (not args.no_checkpoint) + ["tensorboard/"] * args.tensorboard
    print(f"outputs in {out}/: {', '.join(written)}")
    if not args.no_checkpoint:
        picture = f" --picture {os.path.join(out, 'paths.png')}" if config.env.startswith("maze") else ""
        print(f"watch the policy: python -m agpo_jax.play {out}{picture}")
    return result


def main(argv: Optional[List[str]] = None) -> None:
    """The console entry point: a user's mistake or a stopped run is one line, not a traceback."""
    from agpo_jax.demos import DemoError
    from agpo_jax.envs import EnvError
    try:
        run(argv)
    except RunStopped as stop:
        print(f"error: {stop}" if stop.code != 130 else str(stop), file=sys.stderr)
        if stop.code == 130:
            # An interrupt can land inside XLA's compile; the interpreter's normal teardown
            # can then crash in jax's threads. Everything worth keeping is on disk already.
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(130)
        sys.exit(stop.code)
    except (DemoError, EnvError) as error:
        print(f"error: {error}", file=sys.stderr)
        sys.exit(2)
    except KeyboardInterrupt:  # before the run began: nothing was written
        print("interrupted", file=sys.stderr)
        sys.exit(130)


if __name__ == "__main__":
    main()
