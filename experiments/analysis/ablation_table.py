"""The AGPO ablations' table (experiments/results/agpo_ablations.md) from their records.

    python experiments/analysis/ablation_table.py [--task maze]
    python experiments/analysis/ablation_table.py --task maze --beta   # the beta sweeps
    python experiments/analysis/ablation_table.py --decide calibrate_scores=true calibrate_scores=false

One row per (setting, method) cell under experiments/results/agpo_ablations/<task>/
(or `--records DIR`):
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
RECORDS = os.path.join(ROOT, "experiments", "results", "agpo_ablations")


def mean_of(record, name):
    values = record.get("diagnostics", {}).get(name) or []
    values = [v for v in values if v is not None]
    return float(np.nanmean(np.asarray(values, float))) if values else float("nan")


def rows(task: str, reached: float, records: str = RECORDS):
    for path in sorted(glob.glob(os.path.join(records, task, "*", f"{task}__*.json"))):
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


def beta_rows(task: str, reached: float, records: str = RECORDS):
    """Each program group of the beta sweeps: records hold [evals][programs], beta-major."""
    for path in sorted(glob.glob(os.path.join(records, task, "*", "beta", f"{task}__*.json"))):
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


CHOOSING_TASKS = ("maze", "cartpole_swingup_sparse")
DETECTORS = ("agpo-iforest", "agpo-ocsvm")


def score(task: str, setting: str, records: str = RECORDS):
    """A setting's score on a task (agpo_ablations.md's rule): the mean final return over
    seeds, averaged over the two detectors, and that average's standard error."""
    cells = {r["method"]: r for r in rows(task, float("-inf"), records) if r["setting"] == setting}
    try:
        return _pooled(cells)
    except ValueError as error:
        raise ValueError(f"{task}/{setting} has {error}") from None


# The paper's side of each switch where the shipped side was ours (agpo_ablations.md's
# table): the rule's tie goes to it.
PAPERS = {"calibrate_scores": "false", "quality_buffer": "reservoir", "keep_warmup_rows": "false"}


def papers_side(alternative: str) -> bool:
    """Whether the alternative's last switch (the part after the last '+') is the paper's."""
    name, _, value = alternative.split("+")[-1].partition("=")
    return PAPERS.get(name) == value


def decide(base: str, alternative: str, records=RECORDS, stand_in=None):
    """The rule, fixed before the runs: the alternative replaces the base if it is better
    on both choosing tasks, or better on one by more than one standard error of the
    difference and within one standard error on the other. Otherwise the simpler option:
    the paper's where the switch is one of ours (PAPERS), else the base. `records`: one
    folder, or {task: folder}. `stand_in` ({task: setting}) reads another setting's cells
    for the alternative on that task, where the two run the same program. Returns (adopt,
    per-task (difference, standard error))."""
    folders = records if isinstance(records, dict) else dict.fromkeys(CHOOSING_TASKS, records)
    diffs = {}
    for task in CHOOSING_TASKS:
        cells = (stand_in or {}).get(task, alternative)
        (a, se_a), (b, se_b) = score(task, cells, folders[task]), score(task, base, folders[task])
        diffs[task] = (a - b, float(np.hypot(se_a, se_b)))
    (d1, se1), (d2, se2) = diffs.values()
    better, worse = _wins(d1, se1, d2, se2), _wins(-d1, se1, -d2, se2)
    return better or (papers_side(alternative) and not worse), diffs


def _wins(d1: float, se1: float, d2: float, se2: float) -> bool:
    """Differences d on the two tasks: ahead on both, or clearly on one and close on the other."""
    return (d1 > 0 and d2 > 0) or (d1 > se1 and abs(d2) <= se2) or (d2 > se2 and abs(d1) <= se1)


def _pooled(cells) -> tuple:
    """The rule's score of {method: row} (the detectors' mean of seed means) and its s.e."""
    missing = [m for m in DETECTORS if m not in cells]
    if missing:
        raise ValueError(f"no record of {', '.join(missing)}")
    mean = float(np.mean([cells[m]["mean"] for m in DETECTORS]))
    variance = sum(cells[m]["std"] ** 2 / cells[m]["seeds"] for m in DETECTORS) / len(DETECTORS) ** 2
    return mean, float(np.sqrt(variance))


def beta_pairs(task: str, base: str, records: str) -> dict:
    """{(normalised, β): (score, s.e.)} of the β x advantage-normalisation programs run on
    `base` (folders `base+normalize_advantages=V/beta/`)."""
    groups: dict = {}
    for r in beta_rows(task, float("-inf"), records):
        name, _, value = r["setting"].rpartition("+normalize_advantages=")
        if name == base:
            groups.setdefault((value == "true", r["beta"]), {})[r["method"]] = r
    return {pair: _pooled(cells) for pair, cells in sorted(groups.items())}


def decide_beta(base: str, shipped_beta: dict, records: dict):
    """The rule for β with the advantage normalisation: a (normalised, β) pair replaces the
    shipped one (normalised, shipped_beta[task]; scored on `base`'s own cells) only if it is
    better on both choosing tasks, or better on one by more than one standard error of the
    difference and within one on the other. `records`: {task: folder}. Returns (the pairs
    that pass, {pair: {task: (difference, s.e.)}})."""
    shipped = {task: score(task, base, records[task]) for task in CHOOSING_TASKS}
    pairs = {task: beta_pairs(task, base, records[task]) for task in CHOOSING_TASKS}
    common = sorted(set.intersection(*(set(p) for p in pairs.values())))
    if not common:
        raise ValueError(f"no (normalisation, beta) pair of {base} is recorded on both "
                         f"{' and '.join(CHOOSING_TASKS)}")
    diffs = {pair: {task: (pairs[task][pair][0] - shipped[task][0],
                           float(np.hypot(pairs[task][pair][1], shipped[task][1])))
                    for task in CHOOSING_TASKS} for pair in common}
    passing = [pair for pair, d in diffs.items() if _wins(*d[CHOOSING_TASKS[0]], *d[CHOOSING_TASKS[1]])]
    return passing, diffs


def _print_beta_decision(base: str, records: dict) -> None:
    from agpo_jax.presets import preset
    shipped = {task: preset(task).get("bonus_scale") for task in CHOOSING_TASKS}
    passing, diffs = decide_beta(base, shipped, records)
    print("| advantages | β | " + " | ".join(f"{t}: pair − shipped (s.e.)" for t in CHOOSING_TASKS)
          + " | passes the rule |")
    print("|---|---:|" + "---:|" * len(CHOOSING_TASKS) + "---|")
    for pair, d in diffs.items():
        cols = " | ".join(f"{d[t][0]:+.2f} ({d[t][1]:.2f})" for t in CHOOSING_TASKS)
        print(f"| {'normalised' if pair[0] else 'raw'} | {pair[1]:g} | {cols} | "
              f"{'yes' if pair in passing else 'no'} |")
    print("shipped: " + ", ".join(f"{t} β = {b:g}, normalised" for t, b in shipped.items()))
    print("adopt: " + (", ".join(f"({'normalised' if n else 'raw'}, β = {b:g})"
                                 for n, b in passing) if passing else "none; the shipped pair stays"))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", default="maze")
    parser.add_argument("--reached", type=float, default=0.0,
                        help="a final return above this counts as reaching the reward")
    parser.add_argument("--beta", action="store_true", help="the beta sweeps' table")
    parser.add_argument("--records", default=RECORDS,
                        help="the records' folder (agpo_ablations_rollout: the cells run with "
                             "the entropy at the stored action)")
    parser.add_argument("--decide", nargs=2, metavar=("BASE", "ALTERNATIVE"),
                        help="apply the rule to two settings on the choosing tasks")
    parser.add_argument("--stand-in", action="append", default=[], metavar="TASK=SETTING",
                        help="with --decide: on TASK, SETTING's cells are the alternative's "
                             "(the two run the same program there)")
    parser.add_argument("--decide-beta", metavar="BASE",
                        help="apply the rule to BASE's β x normalisation programs against the "
                             "shipped pair, on the choosing tasks")
    parser.add_argument("--records-of", action="append", default=[], metavar="TASK=DIR",
                        help="with --decide or --decide-beta: TASK's records are in DIR "
                             "(else --records)")
    args = parser.parse_args(argv)
    records = dict.fromkeys(CHOOSING_TASKS, args.records)
    for item in args.records_of:
        task, _, folder = item.partition("=")
        if task not in records:
            parser.error(f"--records-of: {task} is not a choosing task ({', '.join(CHOOSING_TASKS)})")
        records[task] = folder
    if args.decide_beta:
        try:
            _print_beta_decision(args.decide_beta, records)
        except ValueError as error:
            parser.error(str(error))
        return
    if args.decide:
        stand_in = dict(item.partition("=")[::2] for item in args.stand_in)
        unknown = sorted(set(stand_in) - set(CHOOSING_TASKS))
        if unknown:
            parser.error(f"--stand-in: {unknown[0]} is not a choosing task "
                         f"({', '.join(CHOOSING_TASKS)})")
        try:
            adopt, diffs = decide(*args.decide, records=records, stand_in=stand_in)
        except ValueError as error:
            parser.error(str(error))
        for task, (d, se) in diffs.items():
            print(f"{task}: {args.decide[1]} - {args.decide[0]} = {d:+.2f} (s.e. {se:.2f})")
        print(f"{'adopt' if adopt else 'keep'} {args.decide[1] if adopt else args.decide[0]}")
        return
    if args.beta:
        print("| setting | method | β | final return | seeds at the reward | mean A_q(s') | "
              "mean 1 - A_d(s, a) | mean bonus | rewarded episodes |")
        print("|---|---|---:|---:|---:|---:|---:|---:|---:|")
        for r in beta_rows(args.task, args.reached, args.records):
            print(f"| {r['setting']} | {r['method']} | {r['beta']:g} | {r['mean']:.2f} ± "
                  f"{r['std']:.2f} | {r['reached']} of {r['seeds']} | {r['quality']:.3f} | "
                  f"{r['demo_like']:.3f} | {r['bonus']:.3f} | {100 * r['rewarded']:.1f}% |")
        return
    print("| setting | method | final return | seeds at the reward | mean A_q(s') | "
          "mean 1 - A_d(s, a) | mean bonus | rewarded episodes |")
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    for r in rows(args.task, args.reached, args.records):
        print(f"| {r['setting']} | {r['method']} | {r['mean']:.2f} ± {r['std']:.2f} | "
              f"{r['reached']} of {r['seeds']} | {r['quality']:.3f} | {r['demo_like']:.3f} | "
              f"{r['bonus']:.3f} | {100 * r['rewarded']:.1f}% |")


if __name__ == "__main__":
    main()
