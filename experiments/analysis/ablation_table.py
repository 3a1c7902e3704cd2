"""The AGPO ablations' table (experiments/results/agpo_ablations.md) from their records.

    python experiments/analysis/ablation_table.py [--task maze]

One row per (setting, method) cell under experiments/results/agpo_ablations/<task>/:
the final return's mean ± std over seeds, the seeds whose final eval reached the reward
(above `--reached`), and the training diagnostics averaged over the run's chunks and seeds.
"""

from __future__ import annotations

import argparse
import glob
import json
import os

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def mean_of(record, name):
    values = record.get("diagnostics", {}).get(name) or []
    values = [v for v in values if v is not None]
    return float(np.nanmean(np.asarray(values, float))) if values else float("nan")


def rows(task: str, reached: float):
    for path in sorted(glob.glob(os.path.join(ROOT, "experiments", "results", "agpo_ablations",
                                              task, "*", f"{task}__*.json"))):
        with open(path) as f:
            rec = json.load(f)
        final = np.asarray(rec["task_return"][-1])
        yield dict(setting=os.path.basename(os.path.dirname(path)), method=rec["method"],
                   mean=float(final.mean()), std=float(final.std()),
                   reached=int((final > reached).sum()), seeds=len(final),
                   quality=mean_of(rec, "agpo/quality_mean"),
                   demo_like=mean_of(rec, "agpo/demo_likeness_mean"),
                   bonus=mean_of(rec, "bonus/mean"),
                   rewarded=mean_of(rec, "train/rewarded_episode_share"))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", default="maze")
    parser.add_argument("--reached", type=float, default=0.0,
                        help="a final return above this counts as reaching the reward")
    args = parser.parse_args(argv)
    print("| setting | method | final return | seeds at the reward | mean A_q(s') | "
          "mean 1 - A_d(s, a) | mean bonus | rewarded episodes |")
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    for r in rows(args.task, args.reached):
        print(f"| {r['setting']} | {r['method']} | {r['mean']:.2f} ± {r['std']:.2f} | "
              f"{r['reached']} of {r['seeds']} | {r['quality']:.3f} | {r['demo_like']:.3f} | "
              f"{r['bonus']:.3f} | {100 * r['rewarded']:.1f}% |")


if __name__ == "__main__":
    main()
