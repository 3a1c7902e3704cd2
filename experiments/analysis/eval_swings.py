"""How steadily each run holds the reward from eval to eval, read from Fig. 5 records.

    python experiments/analysis/eval_swings.py \\
        --group "AGPO (iforest)" FILE FILE ... --group PPO FILE FILE ... --json OUT

A run's final deterministic eval is one draw of where its policy stands; on a sparse task
a policy near the reward region's edge can be paid at one eval and not at the next. Per
run, over its evals from `--from-step` on (after most runs find the reward), this counts:

- a **collapse**: an eval at or above `--high` followed by the next at or below `--low`;
  the share of the opportunities (evals at or above `--high` that have a next eval) that
  collapse, and the share of runs with at least one collapse;
- the mean absolute change between consecutive evals;
- the run's final eval against the mean of its last three evals.

Each group pools every program of its records; the second and later groups are compared
with the first as a difference with its standard error (binomial for shares).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from typing import Dict, List

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(ROOT, "experiments"))

from provenance import cpu_provenance, write_json  # noqa: E402
from targets import difference  # noqa: E402


def runs(records: List[dict], from_step: float) -> np.ndarray:
    """[runs, evals] of every program's evals at steps >= from_step (the records' eval
    steps must agree)."""
    steps = [tuple(r["steps"]) for r in records]
    if len(set(steps)) != 1:
        raise ValueError("the records' eval steps differ; compare runs of one schedule")
    keep = np.asarray(steps[0]) >= from_step
    if keep.sum() < 2:
        raise ValueError(f"fewer than two evals from step {from_step:,.0f} on")
    return np.concatenate([np.asarray(r["task_return"], float)[keep].T for r in records])


PER_RUN = ("mean_abs_change", "final", "last3")  # measures of each run, as mean ± std over runs


def swings(evals: np.ndarray, high: float, low: float) -> Dict:
    """The measures of the docstring over [runs, evals]; `per_run` keeps each run's value
    of the PER_RUN measures."""
    before, after = evals[:, :-1], evals[:, 1:]
    chance = before >= high
    collapse = chance & (after <= low)
    per_run = dict(mean_abs_change=np.abs(after - before).mean(1), final=evals[:, -1],
                   last3=evals[:, -3:].mean(1))
    return dict(runs=len(evals), opportunities=int(chance.sum()), collapses=int(collapse.sum()),
                runs_with_collapse=int(collapse.any(1).sum()),
                **{k: [float(v.mean()), float(v.std())] for k, v in per_run.items()},
                per_run={k: v.tolist() for k, v in per_run.items()})


def share_difference(k1: int, n1: int, k0: int, n0: int):
    """(p1 - p0, its standard error), None where a group has no cases. The error is
    Agresti and Caffo's (a success and a failure added to each group), which, unlike the
    plain binomial one, is not 0 for a group of 1 of 1 or 0 of 4."""
    if n1 == 0 or n0 == 0:
        return None
    q1, q0 = (k1 + 1) / (n1 + 2), (k0 + 1) / (n0 + 2)
    return k1 / n1 - k0 / n0, math.sqrt(q1 * (1 - q1) / (n1 + 2) + q0 * (1 - q0) / (n0 + 2))


def against(first: Dict, other: Dict) -> Dict:
    """other - first on each measure, with its standard error."""
    out = dict(collapse_share=share_difference(other["collapses"], other["opportunities"],
                                               first["collapses"], first["opportunities"]),
               runs_with_collapse=share_difference(other["runs_with_collapse"], other["runs"],
                                                   first["runs_with_collapse"], first["runs"]))
    for measure in PER_RUN:
        out[measure] = difference(np.asarray(other["per_run"][measure]),
                                  np.asarray(first["per_run"][measure]))
    return out


def report(groups: Dict[str, Dict]) -> str:
    lines = ["| group | runs | collapses / chances | runs with a collapse | mean abs change "
             "| final | mean of last 3 |", "|---|---:|---:|---:|---:|---:|---:|"]
    for name, g in groups.items():
        lines.append(f"| {name} | {g['runs']} | {g['collapses']} / {g['opportunities']} | "
                     f"{g['runs_with_collapse']} of {g['runs']} | {g['mean_abs_change'][0]:.1f} ± "
                     f"{g['mean_abs_change'][1]:.1f} | {g['final'][0]:.1f} ± {g['final'][1]:.1f} | "
                     f"{g['last3'][0]:.1f} ± {g['last3'][1]:.1f} |")
    first, *others = groups
    for name in others:
        for measure, d in against(groups[first], groups[name]).items():
            text = "no cases" if d is None else f"{d[0]:+.3g} (s.e. {d[1]:.3g})"
            lines.append(f"- {name} − {first}, {measure}: {text}")
    return "\n".join(lines)


def main(argv=None) -> Dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--from-step", type=float, default=9_000_000)
    parser.add_argument("--high", type=float, default=300.0)
    parser.add_argument("--low", type=float, default=100.0)
    parser.add_argument("--json", default=None, metavar="FILE")
    parser.add_argument("--group", action="append", nargs="+", default=[], metavar="NAME FILE",
                        help="a group's name, then its records")
    args, rest = parser.parse_known_args(argv)
    if rest:
        parser.error(f"expected --group NAME FILE..., got {rest[0]!r}")
    if not args.group:
        parser.error("give at least one --group NAME FILE...")
    for name, *files in args.group:
        if not files:
            parser.error(f"--group {name!r} has no records")
    groups = [(name, files) for name, *files in args.group]
    if args.low >= args.high:
        parser.error(f"--low {args.low} must be below --high {args.high}")
    for _, files in groups:
        for path in files:
            if not os.path.isfile(path):
                parser.error(f"{path}: no such record")
    out = {}
    for name, files in groups:
        records = []
        for path in files:
            with open(path) as f:
                records.append(json.load(f))
        try:
            out[name] = dict(swings(runs(records, args.from_step), args.high, args.low),
                             records=files)
        except ValueError as error:
            parser.error(f"--group {name!r}: {error}")
    print(report(out))
    if args.json:
        write_json(args.json, dict(cpu_provenance("experiments/analysis/eval_swings.py", argv),
                                   from_step=args.from_step, high=args.high, low=args.low,
                                   groups=out))
    return out


if __name__ == "__main__":
    main()
