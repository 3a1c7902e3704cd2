"""The AGPO ablations' table (experiments/results/agpo_ablations.md) from their records.

    python experiments/analysis/ablation_table.py [--task maze]
    python experiments/analysis/ablation_table.py --task maze --beta   # the beta sweeps

One row per (setting, method) cell under experiments/results/agpo_ablations/<task>/:
the final return's mean ± std over seeds, the seeds whose final eval reached the reward
(above `--reached`), and the training diagnostics averaged over the run's chunks and seeds.
With `--beta`, one row per (setting, method, beta) of the beta-sweep records under
<setting>/beta/.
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


def beta_rows(task: str, reached: float):
    """Each program group of the beta sweeps: records hold [evals][programs], beta-major."""
    for path in sorted(glob.glob(os.path.join(ROOT, "experiments", "results", "agpo_ablations",
                                              task, "*", "beta", f"{task}__*.json"))):
        with open(path) as f:
            rec = json.load(f)
        betas = np.asarray(rec["beta"])
        final = np.asarray(rec["task_return"][-1])
        for beta in sorted(set(betas.tolist())):
            pick = betas == beta
            group = {k: [np.asarray(v, float)[pick] for v in values if v is not None]
                     for k, values in rec.get("diagnostics", {}).items()}
            diag = lambda name: float(np.nanmean(group[name])) if group.get(name) else float("nan")
            yield dict(setting=os.path.basename(os.path.dirname(os.path.dirname(path))),
                       method=rec["method"], beta=beta, mean=float(final[pick].mean()),
                       std=float(final[pick].std()), reached=int((final[pick] > reached).sum()),
                       seeds=int(pick.sum()), quality=diag("agpo/quality_mean"),
                       demo_like=diag("agpo/demo_likeness_mean"), bonus=diag("bonus/mean"),
                       rewarded=diag("train/rewarded_episode_share"))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", default="maze")
    parser.add_argument("--reached", type=float, default=0.0,
                        help="a final return above this counts as reaching the reward")
    parser.add_argument("--beta", action="store_true", help="the beta sweeps' table")
    args = parser.parse_args(argv)
    if args.beta:
        print("| setting | method | β | final return | seeds at the reward | mean A_q(s') | "
              "mean 1 - A_d(s, a) | mean bonus | rewarded episodes |")
        print("|---|---|---:|---:|---:|---:|---:|---:|---:|")
        for r in beta_rows(args.task, args.reached):
            print(f"| {r['setting']} | {r['method']} | {r['beta']:g} | {r['mean']:.2f} ± "
                  f"{r['std']:.2f} | {r['reached']} of {r['seeds']} | {r['quality']:.3f} | "
                  f"{r['demo_like']:.3f} | {r['bonus']:.3f} | {100 * r['rewarded']:.1f}% |")
        return
    print("| setting | method | final return | seeds at the reward | mean A_q(s') | "
          "mean 1 - A_d(s, a) | mean bonus | rewarded episodes |")
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    for r in rows(args.task, args.reached):
        print(f"| {r['setting']} | {r['method']} | {r['mean']:.2f} ± {r['std']:.2f} | "
              f"{r['reached']} of {r['seeds']} | {r['quality']:.3f} | {r['demo_like']:.3f} | "
              f"{r['bonus']:.3f} | {100 * r['rewarded']:.1f}% |")


if __name__ == "__main__":
    main()
