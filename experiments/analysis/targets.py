"""Where AGPO stands against its contenders on one task, read from the cells' records.

    python experiments/analysis/targets.py --task cartpole_swingup_sparse \\
        --agpo "experiments/results/agpo_ablations_u4/cartpole_swingup_sparse/SETTING" \\
        --contenders experiments/results/contenders_u4 --source1 716.7

`--contenders` repeats: a later folder's record of a method replaces an earlier one's (PPO
and RND, which learn from no demos, from one folder; the demo learners at another pool from
the next). Every record that learns from demos must name the same pool (the content hash in
its `demos`), or the script stops: a table that mixes two pools compares two experiments.

One row per method: the final deterministic eval (mean ± std over seeds, and the seeds
above `--reached`), the runs that found the reward (more than 10% of some chunk's training
episodes rewarded), the training rollouts' episode return and rewarded share in the last
chunk (the stochastic policy that learns, which a failing deterministic eval does not
show) and the final mean as a share of Source 1's return. Then each AGPO detector against each
contender, and RND against PPO, as a difference of means with its standard error, on both
measures; "clear" marks a difference larger than its standard error.

`--pool FILE` adds every program of another record of a method (a β sweep's, say) to that
method's runs, for settings whose programs one reads as draws of one distribution:

    python experiments/analysis/targets.py ... --pool "DIR+normalize_advantages=true/beta/T__agpo-iforest.json"
"""

from __future__ import annotations

import argparse
import glob
import json
import os
from typing import Dict

import numpy as np

AGPO = ("agpo-iforest", "agpo-ocsvm")
CONTENDERS = ("ppo", "ppo_bc", "pofd", "rnd")


FOUND = 0.1  # a run found the reward once this share of a chunk's training episodes got some


def _chunks(record: dict, name: str, lanes: int) -> np.ndarray:
    """[chunks, programs] of a diagnostic, NaN where it is missing."""
    chunks = record.get("diagnostics", {}).get(name) or [[None] * lanes]
    return np.asarray([[np.nan if v is None else v for v in chunk] for chunk in chunks], float)


def summary(record: dict, reached: float) -> dict:
    """Per-program finals of a Fig. 5 record, its last chunk's training episode return, and
    the programs that found the reward."""
    final = np.asarray(record["task_return"][-1], float)
    train = _chunks(record, "train/episode_return", len(final))[-1]
    share = _chunks(record, "train/rewarded_episode_share", len(final))
    found = int((np.nan_to_num(share, nan=0.0) > FOUND).any(0).sum())
    return dict(final=final, train=train, reached=int((final > reached).sum()), seeds=len(final),
                found=found, rewarded=share[-1], pools=pools_of(record))


def pools_of(record: dict) -> frozenset:
    """The demo pools a record learned from, as (file, sha256): none for a method without demos."""
    demos = record.get("demos")
    return frozenset({(demos.get("file"), demos.get("sha256"))} if demos else ())


def mixed_pools(cells: Dict[str, dict]) -> str:
    """'' when every run that learned from demos names one pool, else which method names which."""
    if len({sha for c in cells.values() for _, sha in c["pools"]}) <= 1:
        return ""
    return "; ".join(f"{m}: " + ", ".join(f"{f} ({sha[:12]})" for f, sha in sorted(c["pools"]))
                     for m, c in sorted(cells.items()) if c["pools"])


def pooled(a: dict, b: dict) -> dict:
    """One method's runs from two summaries."""
    return dict(**{k: np.concatenate([a[k], b[k]]) for k in ("final", "train", "rewarded")},
                **{k: a[k] + b[k] for k in ("reached", "seeds", "found")},
                pools=a["pools"] | b["pools"])


def load(folders, task: str, reached: float) -> Dict[str, dict]:
    """{method: summary} of every `<task>__<method>.json` in the folders (a later folder's
    record of a method replaces an earlier one's)."""
    cells = {}
    for folder in folders:
        for path in sorted(glob.glob(os.path.join(folder, f"{task}__*.json"))):
            with open(path) as f:
                record = json.load(f)
            cells[record["method"]] = summary(record, reached)
    return cells


def difference(a: np.ndarray, b: np.ndarray):
    """(mean(a) − mean(b), its standard error), std over seeds as the tables print it."""
    a, b = a[np.isfinite(a)], b[np.isfinite(b)]
    return float(a.mean() - b.mean()), float(np.sqrt(a.var() / len(a) + b.var() / len(b)))


def comparisons(cells: Dict[str, dict]):
    """(left, right, measure, difference, standard error) for the comparisons the targets
    name: each AGPO detector against each contender, and RND against PPO."""
    pairs = [(a, c) for a in AGPO for c in CONTENDERS if a in cells and c in cells]
    if "rnd" in cells and "ppo" in cells:
        pairs.append(("rnd", "ppo"))
    for left, right in pairs:
        for measure in ("final", "train"):
            yield (left, right, measure, *difference(cells[left][measure], cells[right][measure]))


def _stat(x: np.ndarray) -> str:
    x = x[np.isfinite(x)]
    return f"{x.mean():.1f} ± {x.std():.1f}" if len(x) else "–"


def table(cells: Dict[str, dict], source1: float) -> str:
    pools = set().union(*(c["pools"] for c in cells.values()))
    lines = [f"Demo pool: {f} (sha256 {sha[:12]}).\n" for f, sha in sorted(pools)]
    lines += ["| method | final eval | runs at the reward (final) | runs that found it (training) "
             "| training return, last chunk | rewarded episodes, last chunk | share of Source 1 |",
             "|---|---:|---:|---:|---:|---:|---:|"]
    for method in CONTENDERS + AGPO:
        if method in cells:
            c = cells[method]
            lines.append(f"| {method} | {_stat(c['final'])} | {c['reached']} of {c['seeds']} | "
                         f"{c['found']} of {c['seeds']} | {_stat(c['train'])} | "
                         f"{100 * np.nanmean(c['rewarded']):.1f}% | "
                         f"{100 * c['final'].mean() / source1:.0f}% |")
    lines += ["", "| comparison | measure | difference (s.e.) | |", "|---|---|---:|---|"]
    for left, right, measure, d, se in comparisons(cells):
        lines.append(f"| {left} − {right} | {measure} | {d:+.1f} ({se:.1f}) | "
                     f"{'clear' if abs(d) > se else 'within the spread'} |")
    return "\n".join(lines)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", required=True)
    parser.add_argument("--agpo", required=True, metavar="DIR", help="folder of AGPO's records")
    parser.add_argument("--contenders", required=True, action="append", metavar="DIR",
                        help="folder of the contenders' records (repeatable: a later folder's "
                             "record of a method replaces an earlier one's)")
    parser.add_argument("--source1", type=float, required=True,
                        help="Source 1's return on the task (the share's denominator)")
    parser.add_argument("--reached", type=float, default=0.0,
                        help="a seed is at the reward when its final eval is above this")
    parser.add_argument("--pool", action="append", default=[], metavar="FILE",
                        help="a record whose every program joins its method's runs")
    args = parser.parse_args(argv)
    for folder in (args.agpo, *args.contenders):
        if not os.path.isdir(folder):
            parser.error(f"{folder} is not a folder")
    for path in args.pool:
        if not os.path.isfile(path):
            parser.error(f"--pool {path}: no such record")
    if args.source1 == 0:
        parser.error("--source1 must not be 0")
    cells = load([*args.contenders, args.agpo], args.task, args.reached)
    if not cells:
        parser.error(f"no {args.task}__*.json records in {args.agpo} or {', '.join(args.contenders)}")
    for path in args.pool:
        with open(path) as f:
            record = json.load(f)
        method, more = record["method"], summary(record, args.reached)
        cells[method] = pooled(cells[method], more) if method in cells else more
    mixed = mixed_pools(cells)
    if mixed:
        parser.error(f"the records learned from different demo pools ({mixed}); "
                     "give folders of one pool")
    print(table(cells, args.source1))


if __name__ == "__main__":
    main()
