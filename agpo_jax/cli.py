"""The command line: `python -m agpo_jax.train [flags]`.

With no flags it runs AGPO (isolation forest) on the maze with the shipped mixed
demos, on a CPU in a few minutes, and writes everything under runs/.

    python -m agpo_jax.train --env halfcheetah --method ppo --seeds 3 --out runs/hc
    python -m agpo_jax.train --out runs/hc --resume          # carry on a killed run
    python -m agpo_jax.train --help                          # every config field

Settings are layered by agpo_jax.resolve: TrainConfig's defaults, then the task's
preset (agpo_jax/presets.py), then the method's, then the flags given. Every setting of
TrainConfig is a flag (`--bonus-scale 0.2`, `--policy-hidden 64,64`), listed by its group.
The run itself (the folder, checkpoints, resume) is agpo_jax/runs.py.
"""

from __future__ import annotations

import argparse
import dataclasses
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


def _parse_value(name: str, text: str):
    from agpo_jax.config import parse_field
    try:
        return parse_field(name, text)
    except ValueError as error:  # "name: expected ..." -> "--name: expected ..."
        raise argparse.ArgumentTypeError(f"--{name.replace('_', '-')}"
                                         f"{str(error)[len(name):]}") from None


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
    from agpo_jax.config import FIELDS, GROUPS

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
    run.add_argument("--eval-batch", type=int, default=None, metavar="N",
                     help="run N chunks, then their N evals in one batch (same numbers, fewer "
                          "sequential eval steps: faster on a GPU; the bar, the CSV and the "
                          "checkpoints move N evals at a time, and the N rows share the batch's "
                          "wall time). N must divide num_evals; 0: config.eval_batch. Default: 1 "
                          "on a CPU, on a GPU up to a fifth of the evals")
    run.add_argument("--video-every", type=int, default=None, metavar="N",
                     help="MuJoCo tasks: render one episode of seed 0's policy after every N-th "
                          "eval and the last into OUT/videos/ (0: after the last only); off by default")
    run.add_argument("--video-format", default="mp4", choices=("mp4", "gif", "html"),
                     help="for --video-every: mp4 (needs ffmpeg), gif, or Brax's html viewer")
    groups = {None: parser.add_argument_group("config: the run (defaults before the task's preset)")}
    for name in GROUPS:
        groups[name] = parser.add_argument_group(f"config: {name}")
    for name, (group, field) in FIELDS.items():
        flags = ["--" + name.replace("_", "-")]
        if name == "total_steps":
            flags.append("--steps")
        groups[group].add_argument(*flags, dest=name, default=None,
                                   type=lambda text, n=name: _parse_value(n, text),
                                   help=f"{FIELD_HELP.get(name, '')} (default: {field.default!r})")
    return parser


def resolve_config(args: argparse.Namespace):
    """(config, the flags given): agpo_jax.resolve of the config flags; raises ValueError
    naming a bad field."""
    from agpo_jax.config import FIELDS
    from agpo_jax.resolve import resolve

    given = {name: getattr(args, name) for name in FIELDS if getattr(args, name) is not None}
    return resolve(given), given


def _options(args: argparse.Namespace) -> "RunOptions":
    from agpo_jax.runs import RunOptions

    return RunOptions(**{f.name: getattr(args, f.name) for f in dataclasses.fields(RunOptions)})


def run(argv: Optional[List[str]] = None) -> Dict[str, Any]:
    from agpo_jax import checkpoint, runs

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
    ckpt_dir = os.path.join(args.out, "checkpoints")
    if args.resume:
        config, args.seeds = runs.load_saved_config(args.out, given, args.seeds, parser.error)
    args.seeds = args.seeds or 1
    options = _options(args)
    evals_saved = checkpoint.latest_step(ckpt_dir) if args.resume else None
    group = runs.prepare(options, config, parser.error, evals_saved)
    if args.resume and evals_saved is None:
        print(f"--resume: {ckpt_dir} holds no checkpoint; starting the run from the beginning",
              file=sys.stderr)
    # Everything below may be slow; all checks that can fail on bad input are done by now,
    # except the demo file and the checkpoint, which are read (and checked) before any compile.
    with runs.Interrupts() as interrupts:
        try:
            return runs.train(options, config, group, interrupts)
        except KeyboardInterrupt:
            done = checkpoint.latest_step(ckpt_dir)
            where = (f"after eval {done}/{config.num_evals}" if done else "before its first checkpoint")
            raise runs.RunStopped(f"interrupted {where}; continue with: "
                                  f"{runs.resume_command(args.out)}", 130) from None


def main(argv: Optional[List[str]] = None) -> None:
    """The console entry point: a user's mistake or a stopped run is one line, not a traceback."""
    from agpo_jax.demos import DemoError
    from agpo_jax.envs import EnvError
    from agpo_jax.runs import RunStopped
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
