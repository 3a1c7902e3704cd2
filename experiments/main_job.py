"""The main job (`make train`: AGPO with the isolation forest on the maze) beside every
contender, each run the same way, recorded in one JSON file.

    python experiments/main_job.py                     # 3 seeds, all methods, 2 at a time
    python experiments/main_job.py --methods ppo,agpo --seeds 5 --out /tmp/job
    python experiments/main_job.py --out /tmp/job --total-steps 200000   # others go to train

Each run is `python -m agpo_jax.train --method M [--detector D] --seeds N`; its config.json
and metrics.csv are kept in OUT/maze_main_job/<name>/, and OUT/maze_main_job.json holds
every run's final deterministic eval per seed, with the commit, card, date and command.
"""

from __future__ import annotations

import argparse
import csv
import datetime
import os
import shutil
import subprocess
import sys
import tempfile

import provenance

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RUNS = {"agpo": ["--method", "agpo"], "agpo-ocsvm": ["--method", "agpo", "--detector", "ocsvm"],
        "ppo": ["--method", "ppo"], "ppo_bc": ["--method", "ppo_bc"],
        "pofd": ["--method", "pofd"], "rnd": ["--method", "rnd"]}


def final_evals(metrics_csv: str, seeds: int) -> tuple:
    """(the last eval's task return per seed, its env step) from a run's metrics.csv."""
    with open(metrics_csv) as f:
        last = list(csv.DictReader(f))[-1]
    return [float(last[f"task_return_seed{i}"]) for i in range(seeds)], int(last["step"])


def device() -> str:
    import jax
    return f"{provenance.device_kind()} ({os.cpu_count()} cores, jax {jax.__version__})"


def run_all(names, seeds: int, jobs: int, scratch: str, extra: list) -> dict:
    """Starts the runs `jobs` at a time; returns {name: (command, run folder)}."""
    pending, running, done = list(names), [], {}
    while pending or running:
        while pending and len(running) < jobs:
            name = pending.pop(0)
            out = os.path.join(scratch, name)
            args = RUNS[name] + ["--seeds", str(seeds)] + extra + ["--out", "OUT", "--quiet",
                                                                    "--no-plot"]
            proc = subprocess.Popen([sys.executable, "-m", "agpo_jax.train"]
                                    + [out if a == "OUT" else a for a in args], cwd=ROOT)
            running.append((name, args, out, proc))
        name, args, out, proc = running.pop(0)
        if proc.wait() != 0:
            raise SystemExit(f"main_job: {name} exited with {proc.returncode}")
        done[name] = (" ".join(["python -m agpo_jax.train"] + args), out)
        print(f"{name}: done", flush=True)
    return done


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--methods", default=",".join(RUNS))
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--out", default=os.path.join(ROOT, "experiments", "results"))
    args, extra = parser.parse_known_args(argv)
    names = [m for m in args.methods.split(",") if m]
    unknown = [m for m in names if m not in RUNS]
    if unknown or not names:
        parser.error(f"--methods: {unknown[0] if unknown else 'none'} is not one of {', '.join(RUNS)}")
    if args.seeds < 1:
        parser.error("--seeds must be at least 1")
    folder = os.path.join(args.out, "maze_main_job")
    record = os.path.join(args.out, "maze_main_job.json")
    if os.path.exists(record) or os.path.exists(folder):
        parser.error(f"{record} or {folder} exists: move it away first (nothing is overwritten)")
    with tempfile.TemporaryDirectory() as scratch:
        done = run_all(names, args.seeds, max(1, args.jobs), scratch, extra)
        methods = {}
        for name, (command, out) in done.items():
            finals, steps = final_evals(os.path.join(out, "metrics.csv"), args.seeds)
            methods[name] = dict(command=command, final_by_seed=finals,
                                 final_mean=sum(finals) / len(finals), env_steps=steps)
            os.makedirs(os.path.join(folder, name))
            for kept in ("config.json", "metrics.csv"):
                shutil.copy(os.path.join(out, kept), os.path.join(folder, name, kept))
    provenance.write_json(record, dict(
        task="maze", seeds=args.seeds, commit=provenance.commit(), device=device(),
        date=datetime.date.today().isoformat(),
        command=provenance.command("experiments/main_job.py", argv),
        note="make train's job (AGPO, iforest) and each contender, run the same way",
        methods=methods))
    for name, entry in methods.items():
        print(f"{name}: final {entry['final_mean']:.2f} ({', '.join(f'{x:.2f}' for x in entry['final_by_seed'])})")


if __name__ == "__main__":
    main()
