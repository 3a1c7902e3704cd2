"""Where a run's bonus paid as it trained: B, A_q and 1 - A_d along the cart's position.

    python experiments/analysis/bonus_over_training.py AGPO_RECORD.json [--json OUT]

AGPO_RECORD is an AGPO cell's fig5 record on a cartpole task that ran with
`--detectors-every-call` (its `detector_snapshots`: the detectors after each call, after
every eval with `--eval-batch 1`). Each program's detectors at each snapshot score one
state per grid point: the pole upright and at rest, the cart at rest at x (-0.6 to 0.6 m),
the action 0, and s' = s, the state that a policy balancing there holds. What it asks: did
the bonus, as the run had it while it trained, pay a balance just outside the reward's band
(0.25 < |x| <= 0.35, where the forest's programs learn to hold the pole) more than one at
the centre (|x| < 0.1)? Per snapshot and program: each factor at each x, and
`edge_minus_centre`, B's mean over the edge's grid points less its mean over the centre's.
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import Dict, Sequence

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "experiments"))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from provenance import cpu_provenance, write_json  # noqa: E402
from demo_likeness import read_agpo_cartpole_record  # noqa: E402
from final_bonus import load_programs, record_scorer  # noqa: E402

XS = tuple(np.round(np.arange(-0.6, 0.601, 0.05), 2).tolist())
UPRIGHT_AT_REST = (0.0, 1.0, 0.0, 0.0, 0.0)  # cartpole's [x, cos, sin, x_dot, theta_dot]
CENTRE, EDGE = (0.0, 0.1), (0.25, 0.35)  # |x| ranges: [lo, hi) and (lo, hi]


def grid_scores(scores, programs: Sequence, base: Sequence[float], index: int,
                values: Sequence[float], action_size: int) -> Dict[str, np.ndarray]:
    """{factor: [programs, len(values)]}: each program's A_q(s), 1 - A_d(s, 0) and B at the
    states `base` with coordinate `index` set to each value (s' = s)."""
    obs = np.tile(np.asarray(base, np.float32), (len(values), 1))
    obs[:, index] = values
    action = np.zeros((len(values), action_size), np.float32)
    factors = [scores(state, obs, action, obs) for state in programs]  # (A_q, 1 - A_d) each
    quality, demo_like = (np.stack([np.asarray(f[i]) for f in factors]) for i in (0, 1))
    return {"A_q": quality, "1 - A_d": demo_like, "B": quality * demo_like}


def centre_and_edge(values: Sequence[float]):
    """Boolean masks over `values`: the centre's grid points and the edge's."""
    x = np.abs(np.asarray(values))
    return (x >= CENTRE[0]) & (x < CENTRE[1]), (x > EDGE[0]) & (x <= EDGE[1])


def edge_minus_centre(values: Sequence[float], b: np.ndarray) -> np.ndarray:
    """[programs] B's mean over the edge's grid points less its mean over the centre's."""
    centre, edge = centre_and_edge(values)
    return b[:, edge].mean(axis=1) - b[:, centre].mean(axis=1)


def load_snapshots(record_path: str):
    """(record, config, scores, action size, [(evals, [programs] detectors)]) of a record's
    detector snapshots."""
    record, config, env, pairs, scores = record_scorer(record_path)
    folder = os.path.dirname(record_path)
    snapshots = [(evals, load_programs(os.path.join(folder, name), record, config, env, pairs))
                 for evals, name in record["detector_snapshots"]]
    return record, config, scores, env.action_size, snapshots


def measure(record_path: str, base=UPRIGHT_AT_REST, index: int = 0, values=XS) -> Dict:
    """Per snapshot: the env steps it came at, each factor over `values`, edge_minus_centre."""
    record, config, scores, action_size, snapshots = load_snapshots(record_path)
    rows = []
    for evals, programs in snapshots:
        factors = grid_scores(scores, programs, base, index, values, action_size)
        rows.append(dict(evals=evals, env_steps=record["steps"][evals - 1],
                         factors={f: v.round(4).tolist() for f, v in factors.items()},
                         edge_minus_centre=edge_minus_centre(values, factors["B"]).round(4).tolist()))
    return dict(x=list(values), snapshots=rows, detector=config.agpo.detector)


def table(result: Dict) -> str:
    lines = ["| env steps | B at the centre (mean over programs) | B at the edge | edge − centre, "
             "per program |", "|---:|---:|---:|---|"]
    centre, edge = centre_and_edge(result["x"])
    for row in result["snapshots"]:
        b = np.asarray(row["factors"]["B"])
        per = ", ".join(f"{d:+.3f}" for d in row["edge_minus_centre"])
        lines.append(f"| {row['env_steps']:,} | {b[:, centre].mean():.3f} | "
                     f"{b[:, edge].mean():.3f} | {per} |")
    return "\n".join(lines)


def main(argv=None) -> Dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("record", help="an AGPO cell's fig5 record (.json) on a cartpole task")
    parser.add_argument("--json", default=None, metavar="FILE", help="write the rows here too")
    args = parser.parse_args(argv)
    record = read_agpo_cartpole_record(parser, args.record)
    if not record.get("detector_snapshots"):
        parser.error(f"{args.record} kept no detector snapshots; run its cell with fig5.py "
                     f"--detectors-every-call --eval-batch 1")
    result = measure(args.record)
    print(table(result))
    if args.json:
        write_json(args.json, {**cpu_provenance("experiments/analysis/bonus_over_training.py",
                                                argv), "record": args.record, **result})
    return result


if __name__ == "__main__":
    main()
