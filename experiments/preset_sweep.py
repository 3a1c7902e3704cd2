"""PPO preset candidates at the paper's budget: run them as Fig. 5 cells, then report.

Each candidate is a set of TrainConfig overrides on top of the task's shipped preset
(agpo_jax/presets.py). A candidate is one `experiments/fig5.py` cell (PPO, 5 seeds,
20M env steps; 10M on reacher), recorded as
`experiments/results/presets/sweep/<candidate>/<task>__ppo.json`. Cells are run as
separate processes, `--jobs` at a time, so several small cells share one GPU.

    python experiments/preset_sweep.py --task cartpole_swingup --task finger_spin --jobs 8
    python experiments/preset_sweep.py --list
    python experiments/preset_sweep.py --report     # the sweep's table
    python experiments/preset_sweep.py --write      # presets.json and presets.md, curves
    python experiments/preset_sweep.py --task hopper --sweep runs/sweep   # records elsewhere

The rule that picks a task's preset is fixed here, before the cells run (`choose`):
the candidate with the highest 5-seed mean final return; a candidate whose mean is
within one standard error of the difference of the best is preferred if it takes
more env steps per update (fewer, cheaper updates), and then the shipped preset.
A sparse task takes its dense task's choice (cartpole_swingup_sparse from
cartpole_swingup; halfcheetah_sparse and walker2d_sparse from their dense tasks), so
the sparse tasks test the choice rather than make it. A task's later rounds of
candidates (`ROUNDS`, each fixed before its cells run) join the choice once all of a
round's cells are recorded. A candidate that the non-finite guard stops is recorded as
diverged (fig5.py's `<task>__ppo.diverged.json`): it completes its round and is never chosen.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

from agpo_jax.presets import PUREJAXRL
from fig5 import diverged_path

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SWEEP = os.path.join(ROOT, "experiments", "results", "presets", "sweep")
# The cells run while the entropy bonus was estimated at the stored action (the default
# then; experiments/results/entropy.md). A task takes its choice from SWEEP once all its
# candidates are recorded there, else from here.
ARCHIVE = os.path.join(ROOT, "experiments", "results", "presets", "sweep_rollout")
# bench_train.py's records of one shipped preset's 5-seed PPO row alone on a card
# (`--rows ppo_5 --out BENCH/<task>.md`): what a cell costs without other runs beside it.
BENCH = os.path.join(ROOT, "experiments", "results", "bench", "presets")

# Candidates change the sample regime first: env steps per update
# (num_envs x unroll_length x batch_size x num_minibatches / num_envs), then epochs.
DMC = {
    # MuJoCo Playground's dm_control brax_ppo_config (the source settings): 983,040 steps/update.
    "playground": {},
    # The same coefficients with 4x and 16x more updates in the budget.
    "u4": dict(batch_size=512, num_minibatches=16),
    "u1": dict(batch_size=256, num_minibatches=8),
    "u1e4": dict(batch_size=256, num_minibatches=8, update_epochs=4),
}
LOCOMOTION = {
    # Brax's halfcheetah notebook settings (the source settings): 327,680 steps/update.
    "brax": {},
    # The same with 8x more updates (40,960 steps/update).
    "u1": dict(batch_size=64, num_minibatches=32),
    # PureJaxRL's ppo_continuous_action.py (hopper), with our loss: agpo_jax.presets.PUREJAXRL.
    "purejaxrl": PUREJAXRL,
}
# A task's later rounds: candidates added after its first round's cells, each fixed before
# its own cells run (the reasons in experiments/RESULTS.md). The rule chooses over every
# round once all are recorded; until then over the complete leading rounds.
FINGER_ROUND2 = {
    # 16x updates with PureJaxRL's 256 x 256 networks for the policy and the value.
    "u1w": dict(batch_size=256, num_minibatches=8, policy_hidden=(256, 256),
                value_hidden=(256, 256)),
    # PureJaxRL's settings whole, which lifted hopper from Brax's plateau.
    "purejaxrl": PUREJAXRL,
}
# Round 2's wide networks passed 800 at some eval in every seed and fell back between evals
# (9 of 45 eval-to-eval steps down by more than 200; experiments/RESULTS.md). A step size
# that falls over the run (PureJaxRL's anneal_lr) is the change tried against that.
FINGER_ROUND3 = {
    "u1w_anneal": dict(FINGER_ROUND2["u1w"], anneal_learning_rate=True),
    "u1_anneal": dict(DMC["u1"], anneal_learning_rate=True),
}
SWIMMER_ROUND2 = {
    # The discount of the RL Baselines3 Zoo's PPO for Swimmer (gamma 0.9999; its other
    # settings are SB3's defaults). Tried because the swimmer's reward is a slow forward
    # speed, which a shorter horizon may not credit to the strokes that build it up.
    "purejaxrl_g9999": dict(PUREJAXRL, discounting=0.9999),
    "brax_g9999": dict(discounting=0.9999),
}
ROUNDS = {"cartpole_swingup": [DMC], "finger_spin": [DMC, FINGER_ROUND2, FINGER_ROUND3],
          "hopper": [LOCOMOTION], "walker2d": [LOCOMOTION], "swimmer": [LOCOMOTION, SWIMMER_ROUND2],
          "reacher": [LOCOMOTION], "halfcheetah": [LOCOMOTION]}
FAMILY = {task: {c: s for r in rounds for c, s in r.items()} for task, rounds in ROUNDS.items()}
DENSE_OF = {"cartpole_swingup_sparse": "cartpole_swingup", "halfcheetah_sparse": "halfcheetah",
            "walker2d_sparse": "walker2d"}
# Fig. 5 folders whose PPO cells may have run a sparse task at its dense task's choice (the
# AGPO ablations' contenders). A sparse task's row comes from the sweep's folder of that
# choice, else from the first of these whose cell trained with the same PPO settings.
PPO_CELLS = (os.path.join(ROOT, "experiments", "results", "contenders_u4"),)


def record_path(task: str, candidate: str, sweep: str = SWEEP) -> str:
    return os.path.join(sweep, candidate, f"{task}__ppo.json")


def outcome_path(task: str, candidate: str, sweep: str = SWEEP):
    """The candidate's record, or the record that it diverged; None before either."""
    path = record_path(task, candidate, sweep)
    return next((p for p in (path, diverged_path(path)) if os.path.exists(p)), None)


def candidate_settings(task: str, candidate: str) -> dict:
    """The --set overrides that make the shipped preset run `candidate`: the task's source
    settings where the shipped choice differs from them, then the candidate's changes."""
    from agpo_jax.presets import preset, source_preset
    shipped, source = preset(task), source_preset(task)
    undo = {k: v for k, v in source.items() if shipped.get(k) != v}
    return {**undo, **FAMILY[task][candidate]}


def fig5_command(task: str, candidate: str, time_budget, progress_root, sweep: str = SWEEP) -> list:
    overrides = candidate_settings(task, candidate)
    sets = []
    for name, value in overrides.items():
        text = ",".join(map(str, value)) if isinstance(value, tuple) else str(value)
        sets += ["--set", f"{name}={text}"]
    cmd = [sys.executable, os.path.join(ROOT, "experiments", "fig5.py"), "--task", task,
           "--method", "ppo", "--results", os.path.join(sweep, candidate)] + sets
    if time_budget:
        cmd += ["--time-budget", str(time_budget)]
    if progress_root:
        cmd += ["--progress", os.path.join(progress_root, f"{task}__{candidate}")]
    return cmd


def run(tasks, candidates, jobs, time_budget, progress_root, log_dir, sweep: str = SWEEP):
    """Runs the cells missing from `sweep`, `jobs` processes at a time; each cell logs to
    log_dir."""
    queue = [(t, c) for t in tasks for c in FAMILY[t]
             if (not candidates or c in candidates) and not outcome_path(t, c, sweep)]
    os.makedirs(log_dir, exist_ok=True)
    running = []
    t_start = time.time()
    while queue or running:
        while queue and len(running) < jobs:
            task, candidate = queue.pop(0)
            budget = None if time_budget is None else max(30.0, time_budget - (time.time() - t_start))
            log = open(os.path.join(log_dir, f"{task}__{candidate}.log"), "a")
            proc = subprocess.Popen(fig5_command(task, candidate, budget, progress_root, sweep),
                                    stdout=log, stderr=subprocess.STDOUT, cwd=ROOT)
            running.append((task, candidate, proc, log))
            print(f"started {task} {candidate}", flush=True)
        time.sleep(2.0)
        for item in list(running):
            task, candidate, proc, log = item
            if proc.poll() is not None:
                log.close()
                running.remove(item)
                path = outcome_path(task, candidate, sweep)
                done = ("not finished" if path is None else
                        "diverged" if path.endswith(".diverged.json") else "recorded")
                print(f"{task} {candidate}: exit {proc.returncode}, {done} "
                      f"({time.time() - t_start:.0f} s)", flush=True)


def load(task: str, sweep: str = SWEEP):
    """{candidate: record} of the recorded cells of `task` in `sweep` (a diverged one's
    record has "diverged", the guard's message, and no final return)."""
    out = {}
    for candidate in FAMILY.get(task, {}):
        path = outcome_path(task, candidate, sweep)
        if path:
            with open(path) as f:
                out[candidate] = json.load(f)
    return out


def decided(task: str, sweep: str = SWEEP) -> dict:
    """{candidate: record} the rule chooses from: the recorded cells of the task's complete
    leading rounds ({} while its first round is incomplete)."""
    records, out = load(task, sweep), {}
    for round_ in ROUNDS.get(task, []):
        if not set(round_) <= set(records):
            break
        out.update({c: records[c] for c in round_})
    return out


def steps_per_update(config: dict) -> int:
    unrolls = config["batch_size"] * config["num_minibatches"] // config["num_envs"]
    return config["num_envs"] * config["unroll_length"] * unrolls


def choose(records: dict) -> str:
    """The rule in the module docstring: the best mean, then bigger updates within one s.e.
    Diverged candidates are never chosen."""
    import math

    order = list(records)  # the candidates' listed order puts the shipped preset first
    records = {c: r for c, r in records.items() if "diverged" not in r}
    if not records:
        raise ValueError("no recorded candidate finished")

    def se(rec):
        return rec["final_std"] / math.sqrt(rec["seeds"])

    best = max(records, key=lambda c: records[c]["final_mean"])
    close = [c for c, r in records.items()
             if records[best]["final_mean"] - r["final_mean"] <= math.hypot(se(r), se(records[best]))]
    return max(close, key=lambda c: (steps_per_update(records[c]["config"]), -order.index(c)))


def _num(x: float) -> str:
    """Two decimals below 10 (reacher's returns, the s.e. counts), one above."""
    return f"{x:.2f}" if abs(x) < 10 else f"{x:.1f}"


def report(sweep: str = SWEEP):
    """The sweep's table rows, one per recorded cell."""
    lines = ["| task | candidate | steps/update | updates | final return (5 seeds) | GPU-min | card |",
             "|---|---|---:|---:|---:|---:|---|"]
    for task in FAMILY:
        records = load(task, sweep)
        for candidate, rec in records.items():
            spu = steps_per_update(rec["config"])
            if "diverged" in rec:
                lines.append(f"| {task} | {candidate} | {spu:,} | "
                             f"{rec['config']['total_steps'] // spu} | diverged: "
                             f"{rec['diverged']} | | {rec['device']} |")
                continue
            lines.append(f"| {task} | {candidate} | {spu:,} | {rec['env_steps_per_seed'] // spu} | "
                         f"{_num(rec['final_mean'])} ± {_num(rec['final_std'])} | "
                         f"{rec['gpu_minutes']:.2f} | {rec['device']} |")
        choosing = decided(task, sweep)
        if choosing:
            pending = [c for c in records if c not in choosing]
            lines.append(f"| {task} | **chosen: {choose(choosing)}**" +
                         (f" (before {', '.join(pending)})" if pending else "") + " | | | | | |")
    return "\n".join(lines)


def readings(sweep: str = SWEEP) -> list:
    """One sentence per swept task: the chosen candidate against each other, in s.e."""
    import math
    out = []
    for task in FAMILY:
        records = decided(task, sweep)
        if len(records) < 2:
            continue
        best = choose(records)
        parts = []
        for c, r in records.items():
            if c == best:
                continue
            if "diverged" in r:
                parts.append(f"{c} diverged")
                continue
            se = math.hypot(r["final_std"], records[best]["final_std"]) / math.sqrt(r["seeds"])
            diff = r["final_mean"] - records[best]["final_mean"]
            parts.append(f"{c} {'+' * (diff >= 0)}{_num(diff)} "
                         f"({'+' * (diff >= 0)}{_num(diff / se)} s.e.)")
        out.append(f"{task}: {best} is chosen; against it " + ", ".join(parts) + ".")
    return out


def markdown(entries: dict) -> str:
    """presets.md: the rule, every recorded cell, the choices and the tasks not swept yet."""
    rule = __doc__.split("The rule that picks a task's preset is fixed here, before the cells run (`choose`):\n")[1]
    lines = ["# PPO presets at the paper's budget", "",
             "Written by `python experiments/preset_sweep.py --write` from the cell records in",
             "`experiments/results/presets/sweep/<candidate>/<task>__ppo.json` (each holds its",
             "command, commit, card, date and full config). Every cell: PPO, 5 seeds, 20M env",
             "steps, the final deterministic eval as mean ± std over seeds. GPU-minutes are each",
             "cell's wall time on a card it shared with the other runs of its calls (its task's",
             "other candidates, at times other cells); \"A cell's cost alone\" below gives the",
             "cost of a cell alone on the card.", "",
             "The rule, fixed before the cells ran:", "", rule.strip(), "",
             "## The cells (entropy estimated at a resampled action, the default)", "",
             report(), "", "Reading (s.e.: standard error of a difference of two 5-seed means):",
             ""] + [f"- {line}" for line in readings() or ["no task has two candidates here yet."]] + [
             "", "## Earlier cells (entropy estimated at the stored action)", "",
             "`experiments/results/presets/sweep_rollout/`: run before the default estimate",
             "changed (experiments/results/entropy.md). A task whose cells at the current",
             "default are not all recorded keeps the choice made here.", "",
             report(ARCHIVE), ""] + [f"- {line}" for line in readings(ARCHIVE)] + [
             "", "## Shipped", "",
             "| task | shipped candidate | cells in | steps/update | final return (5 seeds) |",
             "|---|---|---|---:|---:|"]
    for task, e in entries.items():
        lines.append(f"| {task} | {e['candidate']} | {e['sweep']} | {e['steps_per_update']:,} | "
                     f"{_num(e['return_mean'])} ± {_num(e['return_std'])} |")
    lines += ["", "## A cell's cost alone", "", *cost_lines(entries)]
    left = [t for t in list(FAMILY) + list(DENSE_OF) if t not in entries]
    if left:
        lines += ["", "Not chosen yet (a round of candidates, or the dense task's choice, is not",
                  "all recorded), so shipped with the settings their comments in",
                  f"`agpo_jax/presets.py` cite: {', '.join(left)}."]
    return "\n".join(lines) + "\n"


def cost_lines(entries: dict) -> list:
    """The shipped presets' benches (BENCH/<task>.json): env steps/s of 5 seeds on one card
    with nothing beside them, and the GPU-minutes of a 5-seed cell at that rate (compile,
    then every seed's budget, evals included)."""
    lines = ["`python experiments/bench_train.py --env TASK --rows ppo_5 --steps 2000000 --out",
             "experiments/results/bench/presets/TASK.md` (2M env steps a seed, one eval; env steps/s",
             "over all five seeds, the eval counted). Cell minutes: compile + 5 × budget / rate.",
             "Settings changed: the bench's `--set`, over the preset at its commit.", "",
             "| task | env steps/s | training steps/s | compile s | cell minutes | card | commit | settings changed |",
             "|---|---:|---:|---:|---:|---|---|---|"]
    missing = []
    for task, e in entries.items():
        path = os.path.join(BENCH, f"{task}.json")
        if not os.path.exists(path):
            missing.append(task)
            continue
        with open(path) as f:
            bench = json.load(f)
        row = bench["results"].get("ppo_5", {})
        if "steps_per_s" not in row:
            continue
        minutes = (row["compile_s"] + row["seeds"] * e["env_steps"] / row["steps_per_s"]) / 60
        lines.append(f"| {task} | {row['steps_per_s']:,.0f} | {row['train_steps_per_s']:,.0f} | "
                     f"{row['compile_s']:.0f} | {minutes:.1f} | {bench['device']} | {bench['commit']} | "
                     f"{', '.join(bench.get('settings', [])) or '–'} |")
    if missing:
        lines += ["", f"Not benched alone: {', '.join(missing)}."]
    return lines


def sweep_of(task: str) -> str:
    """The sweep a task's choice comes from: SWEEP once its first round of candidates is
    recorded there, else ARCHIVE."""
    dense = DENSE_OF.get(task, task)
    return SWEEP if decided(dense, SWEEP) else ARCHIVE


def chosen_records() -> dict:
    """{task: (candidate, record, folder)} of the chosen candidate of every task with
    recorded cells (folder: the sweep it was chosen from); a sparse task's own PPO cell at
    its dense task's choice, where recorded (folder: where that cell was found)."""
    out = {}
    for task in FAMILY:
        sweep = sweep_of(task)
        records = decided(task, sweep)
        if records:
            best = choose(records)
            out[task] = (best, records[best], sweep)
    for sparse, dense in DENSE_OF.items():
        if dense not in out:
            continue
        candidate, chosen, sweep = out[dense]
        places = [(record_path(sparse, candidate, sweep), sweep)] + [
            (os.path.join(folder, f"{sparse}__ppo.json"), folder) for folder in PPO_CELLS]
        for path, origin in places:
            if not os.path.exists(path):
                continue
            with open(path) as f:
                rec = json.load(f)
            if same_ppo(rec["config"], chosen["config"]):
                out[sparse] = (candidate, rec, origin)
                break
    return out


def same_ppo(a: dict, b: dict) -> bool:
    """Whether two records' flat configs train PPO alike: every setting but the task and
    the bonuses' own (AGPO, POfD, RND, BC and demo fields, which PPO's cell ignores)."""
    from agpo_jax.config import FIELDS, with_added
    own = {name for name, (group, _) in FIELDS.items() if group not in (None, "ppo")}
    own |= {"env", "bonus_scale"}
    a, b = with_added(a), with_added(b)
    return {k: v for k, v in a.items() if k not in own} == {k: v for k, v in b.items() if k not in own}


def write(results_dir: str) -> list:
    """presets.json (one entry per task, from the chosen cells) and a curve PNG per task."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from provenance import write_json

    entries = {}
    for task, (candidate, rec, sweep) in chosen_records().items():
        entries[task] = dict(candidate=candidate, sweep=os.path.relpath(sweep, ROOT),
                             return_mean=rec["final_mean"],
                             return_std=rec["final_std"], seeds=rec["seeds"],
                             env_steps=rec["env_steps_per_seed"],
                             steps_per_update=steps_per_update(rec["config"]),
                             gpu_minutes=rec["gpu_minutes"], device=rec["device"],
                             commit=rec["commit"], command=rec["command"])
    written = []
    if entries:
        path = os.path.join(results_dir, "presets.json")
        write_json(path, entries)
        written.append(path)
        path = os.path.join(results_dir, "presets.md")
        with open(path, "w") as f:
            f.write(markdown(entries))
        written.append(path)
    for task in FAMILY:  # every recorded cell at the current default, else the archive's
        sweep = SWEEP if load(task, SWEEP) else ARCHIVE
        records = load(task, sweep)
        if not records:
            continue
        fig, ax = plt.subplots(figsize=(6, 4))
        for candidate, rec in records.items():
            if not rec["steps"]:  # the guard stopped it before its first eval
                ax.plot([], [], " ", label=f"{candidate} (diverged before its first eval)")
                continue
            returns = np.asarray(rec["task_return"])
            mean, std = returns.mean(1), returns.std(1)
            stopped = ", diverged" if "diverged" in rec else ""
            ax.plot(rec["steps"], mean,
                    label=f"{candidate} ({steps_per_update(rec['config']):,}/update{stopped})")
            ax.fill_between(rec["steps"], mean - std, mean + std, alpha=0.2)
        at = "a resampled" if sweep == SWEEP else "the stored"
        ax.set_title(f"PPO on {task}: preset candidates, {records[next(iter(records))]['seeds']} "
                     f"seeds, entropy at {at} action", fontsize=9)
        ax.set_xlabel("env steps")
        ax.set_ylabel("eval return")
        ax.legend(fontsize=8)
        fig.tight_layout()
        path = os.path.join(results_dir, "presets", f"{task}.png")
        os.makedirs(os.path.dirname(path), exist_ok=True)
        fig.savefig(path, dpi=100)
        plt.close(fig)
        written.append(path)
    return written


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", action="append", default=[], choices=sorted(FAMILY))
    parser.add_argument("--candidate", action="append", default=[])
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--time-budget", type=float, default=None)
    parser.add_argument("--progress", default=None, metavar="DIR",
                        help="folder for unfinished cells (resumed by the same command)")
    parser.add_argument("--logs", default=None, help="default: the sweep's logs/")
    parser.add_argument("--sweep", default=SWEEP, metavar="DIR",
                        help="the cells' records (default experiments/results/presets/sweep); "
                             "--write always reads the default")
    parser.add_argument("--list", action="store_true")
    parser.add_argument("--report", action="store_true")
    parser.add_argument("--write", action="store_true",
                        help="write experiments/results/presets.json and the curves")
    args = parser.parse_args(argv)
    if args.jobs < 1:
        parser.error(f"--jobs {args.jobs}: give 1 or more")
    for task in args.task:
        unknown = sorted(set(args.candidate) - set(FAMILY[task]))
        if unknown:
            parser.error(f"--candidate {', '.join(unknown)}: not a candidate of {task} "
                         f"({', '.join(FAMILY[task])})")
    if args.list:
        for task, candidates in FAMILY.items():
            done = [c for c in candidates if outcome_path(task, c, args.sweep)]
            named = [c if os.path.exists(record_path(task, c, args.sweep)) else f"{c} (diverged)"
                     for c in done]
            print(f"{task:20s} done: {', '.join(named) or '-'}; left: "
                  f"{', '.join(c for c in candidates if c not in done) or '-'}")
        return
    if args.report:
        print(report(args.sweep))
        return
    if args.write:
        for path in write(os.path.join(ROOT, "experiments", "results")):
            print(path)
        return
    if not args.task:
        parser.error("give --task (or --list / --report)")
    run(args.task, args.candidate, args.jobs, args.time_budget, args.progress,
        args.logs or os.path.join(args.sweep, "logs"), args.sweep)


if __name__ == "__main__":
    main()
