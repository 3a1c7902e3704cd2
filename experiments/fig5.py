"""The paper's Fig. 5 grid, one (task, method) cell per call, resumable.

Each call runs one cell: `--seeds` seeds (default 5) vmapped in one program, for the
paper's budget (20M env steps; 10M for reacher), with the task's preset. It writes
`experiments/results/fig5/<task>__<method>.json`: the learning curve per seed, the
device, the GPU-minutes, the command and the commit; and beside it
`<task>__<method>_policies.npz`, every program's final policy
(`agpo_jax.demos.policies.load_policy(file, k)`), and for AGPO `<task>__<method>_detectors.npz`,
every program's final A_d and A_q (`agpo_jax.bonuses.agpo.load_detectors`; with
`--detectors-every-call` also after each call but the last, `_detectors_evalN.npz`). A cell already
recorded is skipped, so the grid fills over many calls. A cell that the non-finite guard
stops is an outcome too: it writes `<task>__<method>.diverged.json` (the guard's message,
the evals before it, the config and provenance), exits with the message, and is skipped
from then on, like a recorded cell, until that file is removed.

    python experiments/fig5.py --task halfcheetah --method agpo-iforest
    python experiments/fig5.py --list                       # what is done, what is left
    python experiments/fig5.py --task halfcheetah --method pofd --memory   # GiB, no training
    python experiments/fig5.py --plot    # PNGs, mean ± std over seeds: fig5/<task>.png (curves),
                                         # table3/<task>.png (Fig. 7), beta/<task>__<method>.png

A cell longer than a job's time limit runs as several jobs: with `--time-budget` it
stops before a call of evals that would not fit, keeping its progress (an orbax
checkpoint of the train state without the env states, agpo_jax/loop.py) in
`--progress DIR` (default runs/progress/fig5/...), and the same command resumes from there:

    python experiments/fig5.py --task halfcheetah --method ppo --time-budget 540 --progress DIR

The same harness runs the robustness study and the beta sweep, each in its own folder:

    python experiments/fig5.py --task halfcheetah --method pofd --demo-mix demo3   # Table 3 -> table3/
    python experiments/fig5.py --task halfcheetah --method agpo-iforest \
        --beta-sweep 0.01,0.03,0.1,0.3,1 --seeds 2       # all betas x seeds in one program -> beta/
"""

from __future__ import annotations

import argparse
import datetime
import functools
import json
import os
import shutil
import time

from provenance import command, commit, device_kind, write_json

TASKS = ("halfcheetah", "hopper", "reacher", "swimmer", "walker2d", "halfcheetah_sparse",
         "walker2d_sparse", "cartpole_swingup_sparse", "finger_spin")
METHODS = ("ppo", "ppo_bc", "pofd", "rnd", "agpo-iforest", "agpo-ocsvm")
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RESULTS = os.path.join(ROOT, "experiments", "results", "fig5")


def cell_path(task: str, method: str, results: str = RESULTS, demo_mix: str = "",
              beta_sweep: str = "") -> str:
    """fig5/<task>__<method>.json; table3/...__<demo mix>.json; beta/<task>__<method>.json."""
    if demo_mix:
        return os.path.join(os.path.dirname(results), "table3",
                            f"{task}__{method}__{demo_mix.replace(',', '-')}.json")
    if beta_sweep:
        return os.path.join(os.path.dirname(results), "beta", f"{task}__{method}.json")
    return os.path.join(results, f"{task}__{method}.json")


def diverged_path(path: str) -> str:
    """Where a cell that the non-finite guard stopped is recorded, beside its record."""
    return path[:-len(".json")] + ".diverged.json"


def paper_steps(task: str) -> int:
    return 10_000_000 if task == "reacher" else 20_000_000


# Unfinished cells' checkpoints, in the git-ignored runs/ tree beside the CLI's runs.
PROGRESS_ROOT = os.path.join(ROOT, "runs", "progress", "fig5")


def progress_folder(path: str) -> str:
    """Where a cell's unfinished run is kept between calls (git-ignored)."""
    name = os.path.splitext(os.path.basename(path))[0]
    return os.path.join(PROGRESS_ROOT, os.path.basename(os.path.dirname(path)), name)


def cell_config(task: str, method: str, steps: int, overrides: dict):
    """The cell's TrainConfig: the task's preset, the steps, the overrides, the method."""
    from agpo_jax.methods import method_fields
    from agpo_jax.resolve import resolve

    return resolve({"env": task, "total_steps": steps, **overrides, **method_fields(method)})


def programs(config, seeds, betas=None):
    """The cell's vmapped programs: (keys, hparams, in_axes of init and advance). With
    `betas`, ordered beta-major: [beta0 seed0, beta0 seed1, ..., beta1 seed0, ...]."""
    import jax
    import jax.numpy as jnp

    keys = jax.random.split(jax.random.PRNGKey(config.seed), seeds)
    hparams = config.hparams()
    if not betas:
        return keys, hparams, (0, None)
    keys = jnp.tile(keys, (len(betas), 1))
    hparams = jax.tree.map(lambda x: jnp.full(keys.shape[0], x), hparams)
    hparams = hparams.replace(bonus_scale=jnp.repeat(jnp.asarray(betas, jnp.float32), seeds))
    return keys, hparams, (0, 0)


def cell_memory(task, method, seeds, steps, overrides, betas=None):
    """Device memory of the cell's program (agpo_jax.loop's call of `trainer.step`), from XLA's
    compiled memory analysis, without running it: bytes of the arguments (the train
    state), the outputs and the temporaries. A lower bound on a cell's process (the CUDA
    context, the init program and the allocator's slack come on top)."""
    import jax

    from agpo_jax.methods import build

    config = cell_config(task, method, steps, overrides)
    trainer = build(config)
    keys, hparams, in_axes = programs(config, seeds, betas)
    state = jax.eval_shape(jax.vmap(trainer.init, in_axes=in_axes), keys, hparams)
    call = jax.vmap(functools.partial(trainer.step, batch=config.eval_batch), in_axes=in_axes)
    analysis = jax.jit(call).lower(state, hparams).compile().memory_analysis()
    return dict(argument_bytes=int(analysis.argument_size_in_bytes),
                output_bytes=int(analysis.output_size_in_bytes),
                temp_bytes=int(analysis.temp_size_in_bytes))


def run_cell(task, method, seeds, steps, overrides, results, betas=None, time_budget=None,
             progress_dir=None, t_start=None, eval_batch=0, detectors_every_call=False):
    """One vmapped program: `seeds` seeds, or with `betas`, every beta x `seeds` seeds.

    It runs agpo_jax.loop: `eval_batch` chunks (0: loop.default_batch) and their evals per
    call. With `progress_dir` it checkpoints after every call (without the env states:
    a resumed cell starts fresh episodes) and resumes from there; with `time_budget`
    (seconds since `t_start`) it stops before a call that would not fit and returns None.
    The cell's record is written only when all evals are done. With `detectors_every_call`
    an AGPO cell also saves every program's detectors after each call (`save_detectors_at`),
    and its record lists them."""
    import numpy as np

    from agpo_jax import loop
    from agpo_jax.runs import DIAGNOSTICS
    from agpo_jax.methods import build

    config = cell_config(task, method, steps, overrides)
    batch = eval_batch or loop.default_batch(config, time_budget)
    loop.check_batch(batch, config.num_evals)  # before any compile
    trainer = build(config)
    keys, hparams, in_axes = programs(config, seeds, betas)
    saver = loop.Checkpointer(progress_dir, env_states=False, compact=True) if progress_dir else None
    program = loop.start(trainer, keys, hparams, num_evals=config.num_evals, eval_batch=batch,
                         in_axes=in_axes, checkpointer=saver)
    cell = program.meta.get("cell", dict(rows=[], diagnostics=[], compile_s=0.0, calls=0))
    cell["calls"] += 1
    cell["compile_s"] += program.compile_s
    cell.setdefault("devices", []).append(device_kind())  # a resumed cell may change cards
    if program.done:
        print(f"resumed {progress_dir} at eval {program.done} of {config.num_evals}; "
              + ("envs reset" if program.call else "nothing left to train"))

    def each_eval(evaluation):
        metrics = evaluation.metrics
        step = int(metrics["env_steps"][0])
        cell["rows"].append(dict(step=step, task_return=metrics["eval/task_return"].tolist(),
                                 episode_return=metrics["eval/episode_return"].tolist()))
        cell["diagnostics"].append({k: np.asarray(metrics[k]).tolist()  # [programs] each
                                    for k in DIAGNOSTICS if k in metrics})
        print(f"eval {evaluation.number}/{config.num_evals}: step {step:,}, mean return "
              f"{np.mean(cell['rows'][-1]['task_return']):.1f} ({evaluation.train_s:.0f} s)",
              flush=True)

    path = cell_path(task, method, results, config.demo.demo_mix, ",".join(map(str, betas or [])))
    kept = cell.setdefault("detector_snapshots", [])  # [evals done, file]; a resumed cell's too

    def each_call(state, done):
        if detectors_every_call:  # the last call's are the final detectors, saved once below
            kept.append([done, detectors_name(path) if done == config.num_evals
                         else save_detectors_at(path, state, done)])

    try:
        ran = loop.run(program, on_eval=each_eval, on_call=each_call, checkpointer=saver,
                       to_save=lambda: ({"cell": cell}, None), time_budget=time_budget,
                       t_start=t_start)
    except loop.Diverged as error:
        write_json(diverged_path(path), diverged_record(task, method, seeds, config, cell, str(error)))
        raise SystemExit(f"error: {error}; recorded in {diverged_path(path)}") from None
    if not ran.complete:
        print(f"stopping after eval {ran.done} of {config.num_evals}: the time budget of "
              f"{time_budget:.0f} s is near; run the same command again to go on "
              f"(the progress is kept in {progress_dir})")
        return None
    record = cell_record(task, method, seeds, betas, config, cell, ran, batch)
    record["policies"] = save_final_policies(path, config, ran.state, record)
    if config.method == "agpo":
        record["detectors"] = save_final_detectors(path, ran.state)
    if kept:
        record["detector_snapshots"] = kept
    write_json(path, record)
    if progress_dir:
        shutil.rmtree(progress_dir, ignore_errors=True)
        _remove_if_empty(os.path.dirname(progress_dir))
    return record


def cell_record(task, method, seeds, betas, config, cell, ran, batch) -> dict:
    """A finished cell's JSON record: its curves, diagnostics, cost and provenance."""
    import numpy as np

    from agpo_jax.runs import DIAGNOSTICS

    rows = cell["rows"]
    final = np.asarray(rows[-1]["task_return"])
    record = {
        "task": task, "method": method, "seeds": seeds, "env_steps_per_seed": rows[-1]["step"],
        "steps": [r["step"] for r in rows],
        "task_return": [r["task_return"] for r in rows],  # [evals][programs]
        "episode_return": [r["episode_return"] for r in rows],
        # Training diagnostics of each chunk, {name: [evals][programs]} (agpo_jax.runs.DIAGNOSTICS).
        "diagnostics": {k: [chunk.get(k) for chunk in cell["diagnostics"]] for k in DIAGNOSTICS},
        "final_mean": float(final.mean()), "final_std": float(final.std()),
        "compile_s": cell["compile_s"], "train_s": ran.train_s,  # train_s holds the evals
        "eval_batch": batch, "device_calls": cell["calls"],
        "gpu_minutes": (cell["compile_s"] + ran.train_s) / 60.0,
        "devices": cell.get("devices"),  # each call's card
        **cell_provenance(cell, config),
        "demos": demos_record(config),
    }
    if betas:
        record["beta"] = np.repeat(np.asarray(betas), seeds).tolist()  # per program
        finals = final.reshape(len(betas), seeds)
        record["final_by_beta"] = {str(b): dict(mean=float(f.mean()), std=float(f.std()))
                                   for b, f in zip(betas, finals)}
    return record


def diverged_record(task, method, seeds, config, cell, message) -> dict:
    """The record of a cell the non-finite guard stopped: why, and how far it got."""
    rows = cell["rows"]
    return {
        "task": task, "method": method, "seeds": seeds, "diverged": message,
        "steps": [r["step"] for r in rows], "task_return": [r["task_return"] for r in rows],
        "compile_s": cell["compile_s"], "device_calls": cell["calls"],
        **cell_provenance(cell, config),
    }


def cell_provenance(cell, config) -> dict:
    """What every cell record names: its cards, date, command, commit and config."""
    return {"device": " + ".join(dict.fromkeys(cell.get("devices") or [device_kind()])),
            "date": datetime.date.today().isoformat(),
            "command": command("experiments/fig5.py"),
            "commit": commit(), "config": config.flat()}


def save_final_policies(path: str, config, state, record: dict) -> str:
    """Every program's final policy beside the cell's record (PATH_policies.npz, in
    agpo_jax.demos.policies' format: `load_policy(file, k)` is program k's, `python -m
    agpo_jax.play --source FILE:N` plays program N - 1), so that a cell's outcome can be
    examined after it ran: how its policies move. Returns the file's name, relative to the
    record's folder."""
    import jax

    from agpo_jax import envs
    from agpo_jax.demos import policies

    env = envs.make(config.env)
    lanes, seeds = len(record["task_return"][-1]), record["seeds"]
    betas = record.get("beta") or [None] * lanes
    sources = [dict(name=f"program {k + 1} of {lanes}: seed {k % seeds}" +
                    ("" if betas[k] is None else f", beta {betas[k]:g}"),
                    seed=k % seeds, beta=betas[k], final_return=record["task_return"][-1][k])
               for k in range(lanes)]
    header = policies.policy_header(config.env, env, config, sources=sources,
                                    commit=record["commit"], command=record["command"])
    pick = lambda tree, k: jax.tree.map(lambda x: x[k], tree)
    name = os.path.splitext(os.path.basename(path))[0] + "_policies.npz"
    os.makedirs(os.path.dirname(path), exist_ok=True)
    policies.save_policies(os.path.join(os.path.dirname(path), name), header,
                           [pick(state.params["policy"], k) for k in range(lanes)],
                           [pick(state.obs_stats, k) for k in range(lanes)])
    return name


def save_final_detectors(path: str, state) -> str:
    """An AGPO cell's final A_d and A_q, every program's, beside its record
    (PATH_detectors.npz; `agpo_jax.bonuses.agpo.load_detectors` reads it): A_q depends on
    the states a run visited, so only the run can say what it scored at the end. Returns
    the file's name, relative to the record's folder."""
    return _save_detectors(path, state, "")


def save_detectors_at(path: str, state, evals: int) -> str:
    """The cell's detectors after `evals` evals (PATH_detectors_evalN.npz, read as the final
    ones are): A_q is refitted during training, so where the bonus paid at each point of a
    run is only known from the run. Returns the file's name, relative to the record's folder."""
    return _save_detectors(path, state, f"_eval{evals}")


def detectors_name(path: str, suffix: str = "") -> str:
    """PATH_detectors{suffix}.npz's name: the final detectors' with no suffix."""
    return os.path.splitext(os.path.basename(path))[0] + f"_detectors{suffix}.npz"


def _save_detectors(path: str, state, suffix: str) -> str:
    from agpo_jax.bonuses import agpo

    name = detectors_name(path, suffix)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    agpo.save_detectors(os.path.join(os.path.dirname(path), name), state.bonus_state)
    return name


def _remove_if_empty(folder: str) -> None:
    """A finished cell leaves no empty folder of the default progress tree behind."""
    while folder.startswith(PROGRESS_ROOT) and os.path.isdir(folder) and not os.listdir(folder):
        try:
            os.rmdir(folder)
        except OSError:  # another cell just made its folder here
            return
        folder = os.path.dirname(folder)


def demos_record(config):
    """The demo file a cell learned from, by name and content hash (None for no demos)."""
    from agpo_jax.demos import DATA_DIR, demo_file, file_sha256

    if not config.uses_demos:
        return None
    path = demo_file(config)
    shipped = os.path.dirname(os.path.abspath(path)) == os.path.abspath(DATA_DIR)
    return {"file": f"agpo_jax/data/{os.path.basename(path)}" if shipped else path,
            "sha256": file_sha256(path)}


def plot(results):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    written = []
    for task in TASKS + ("maze",):
        cells = [(m, cell_path(task, m, results)) for m in METHODS]
        cells = [(m, p) for m, p in cells if os.path.exists(p)]
        if not cells:
            continue
        fig, ax = plt.subplots(figsize=(6, 4))
        for method, path in cells:
            rec = _read(path)
            steps = np.array(rec["steps"])
            returns = np.array(rec["task_return"])
            mean, std = returns.mean(1), returns.std(1)
            ax.plot(steps, mean, label=method)
            ax.fill_between(steps, mean - std, mean + std, alpha=0.2)
        ax.set_title(task)
        ax.set_xlabel("env steps")
        # The sparse MuJoCo tasks are scored on the dense task's return; the rest on their own.
        dense = task in ("halfcheetah_sparse", "walker2d_sparse")
        ax.set_ylabel("eval task return" + (" (dense)" if dense else ""))
        ax.legend(fontsize=8)
        written.append(_save(fig, os.path.join(results, f"{task}.png")))
    return written + plot_table3(results, plt) + plot_beta(results, plt)


def _seeds(counts) -> str:
    """'1 seed', '5 seeds', '3, 5 seeds': a count (or comma-joined counts) of seeds."""
    return f"{counts} seed" + ("" if str(counts) == "1" else "s")


def _read(path):
    with open(path) as f:
        return json.load(f)


def _save(fig, out):
    """Lay out, write and close one figure; returns its path."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


def table3_points(task: str, results: str = RESULTS):
    """Fig. 7's points for one task: {method: [(demo set, final mean, final std, seeds)]},
    Demo 1 to Demo 5 in order, for every method with a Table 3 cell. Where the task's
    default demo set is Table 3's Demo 1 (5 trajectories per source), the Fig. 5 cell is
    that column, so Demo 1 needs no cell of its own."""
    from agpo_jax.demos import TABLE3, default_mix

    default_is_demo1 = default_mix(task) == TABLE3["demo1"]
    points = {}
    for method in METHODS:
        paths = {name: cell_path(task, method, results, demo_mix=name) for name in TABLE3}
        if not any(os.path.exists(p) for p in paths.values()):
            continue  # no Table 3 cell: the Fig. 5 cell alone is no Fig. 7 line
        if not os.path.exists(paths["demo1"]) and default_is_demo1:
            paths["demo1"] = cell_path(task, method, results)
        points[method] = [(name, rec["final_mean"], rec["final_std"], rec["seeds"])
                          for name, rec in ((n, _read(p)) for n, p in paths.items()
                                            if os.path.exists(p))]
    return points


def demo_set_return(task: str, name: str):
    """The mean return of the demo set `name` as the trainer draws it, or None without a pool."""
    from agpo_jax import demos

    try:
        return demos.shipped_set(task, name).mean_return()
    except demos.DemoError:
        return None


def plot_table3(results, plt):
    """table3/<task>.png: the final return of each method against the demo set (Fig. 7)."""
    from agpo_jax.demos import TABLE3

    written = []
    names = list(TABLE3)
    for task in TASKS + ("maze",):
        points = table3_points(task, results)
        if not points:
            continue
        fig, ax = plt.subplots(figsize=(6, 4))
        for method, rows in points.items():
            x = [names.index(name) for name, *_ in rows]
            ax.errorbar(x, [r[1] for r in rows], yerr=[r[2] for r in rows], marker="o",
                        capsize=3, label=f"{method} ({_seeds(', '.join(sorted({str(r[3]) for r in rows})))})")
        labels = []
        for name in names:
            mean = demo_set_return(task, name)
            labels.append(f"Demo {name[-1]}" + (f"\n{mean:.4g}" if mean is not None else ""))
        ax.set_xticks(range(len(names)), labels)
        ax.set_xlabel("demo set (its mean return)")
        ax.set_ylabel("final eval task return, mean ± std over seeds")
        ax.set_title(f"{task}: Table 3 / Fig. 7")
        ax.legend(fontsize=8)
        written.append(_save(fig, os.path.join(os.path.dirname(results), "table3", f"{task}.png")))
    return written


def plot_beta(results, plt):
    """beta/<task>__<method>.png: the final return against beta, mean ± std over seeds."""
    written = []
    for task in TASKS + ("maze",):
        for method in METHODS:
            path = cell_path(task, method, results, beta_sweep="sweep")  # any betas: one file
            if not os.path.exists(path):
                continue
            rec = _read(path)
            betas = sorted(rec["final_by_beta"], key=float)
            x = [float(b) for b in betas]
            fig, ax = plt.subplots(figsize=(5, 3.5))
            ax.errorbar(x, [rec["final_by_beta"][b]["mean"] for b in betas],
                        yerr=[rec["final_by_beta"][b]["std"] for b in betas], marker="o", capsize=3)
            if min(x) > 0:
                ax.set_xscale("log")
            ax.set_xlabel("beta (bonus_scale)")
            ax.set_ylabel("final eval task return")
            ax.set_title(f"{task} {method}: {_seeds(rec['seeds'])} per beta, "
                         f"{rec['env_steps_per_seed'] / 1e6:.3g}M steps", fontsize=9)
            written.append(_save(fig, os.path.splitext(path)[0] + ".png"))
    return written


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", choices=TASKS + ("maze", "cartpole_swingup"))
    parser.add_argument("--method", choices=METHODS)
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--steps", type=int, default=None, help="default: the paper's budget")
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                        help="config override (for smoke runs), e.g. --set num_envs=16")
    parser.add_argument("--demo-mix", default="", help="a demo composition, e.g. demo3 (Table 3)")
    parser.add_argument("--beta-sweep", default="", help="comma-separated betas, one program")
    parser.add_argument("--results", default=RESULTS)
    parser.add_argument("--time-budget", type=float, default=None,
                        help="seconds for this call; stops before an eval that would not fit")
    parser.add_argument("--progress", default=None, metavar="DIR",
                        help="folder for the unfinished run (default runs/progress/fig5/...; 'none' "
                             "keeps nothing)")
    parser.add_argument("--eval-batch", type=int, default=0, metavar="N",
                        help="run N chunks, then their evals in one batch (default: "
                             "config.eval_batch, the largest divisor of num_evals with "
                             "N x num_eval_envs <= num_envs; with --time-budget at most a "
                             "fifth of the evals, so the cell can stop between calls)")
    parser.add_argument("--memory", action="store_true",
                        help="compile the cell's chunk program and print its device memory "
                             "(arguments, outputs, XLA temporaries) without training: how many "
                             "cells fit on one card at once")
    parser.add_argument("--detectors-every-call", action="store_true",
                        help="an AGPO cell also keeps every program's A_d and A_q after each call "
                             "(PATH_detectors_evalN.npz; after every eval with --eval-batch 1)")
    parser.add_argument("--list", action="store_true")
    parser.add_argument("--plot", action="store_true")
    args = parser.parse_args(argv)
    t_start = time.time()
    if args.list:
        for task in TASKS:
            done = [m for m in METHODS if os.path.exists(cell_path(task, m, args.results))] + [
                f"{m} (diverged)" for m in METHODS
                if os.path.exists(diverged_path(cell_path(task, m, args.results)))]
            print(f"{task:26s} done: {', '.join(done) or '-'}")
            for method, rows in table3_points(task, args.results).items():
                print(f"{'':26s} table3 {method}: {', '.join(r[0] for r in rows)}")
        return None
    if args.plot:
        for path in plot(args.results):
            print(path)
        return None
    if not (args.task and args.method):
        parser.error("give --task and --method (or --list / --plot)")
    path = cell_path(args.task, args.method, args.results, args.demo_mix, args.beta_sweep)
    if os.path.exists(path) and not args.memory:
        print(f"{path} is already recorded; skipping")
        return None
    if os.path.exists(diverged_path(path)) and not args.memory:
        print(f"{diverged_path(path)} records that this cell diverged; skipping (remove it to "
              f"run the cell again)")
        return None
    from agpo_jax.config import parse_assignments
    try:
        overrides = parse_assignments(args.set)
    except ValueError as error:
        parser.error(f"--set: {error}")
    if args.eval_batch < 0:
        parser.error(f"--eval-batch {args.eval_batch}: give a positive count, or 0 for auto")
    if args.detectors_every_call and not args.method.startswith("agpo"):
        parser.error(f"--detectors-every-call: {args.method} has no detectors (an agpo method has)")
    if args.demo_mix:
        overrides["demo_mix"] = args.demo_mix
    betas = [float(b) for b in args.beta_sweep.split(",")] if args.beta_sweep else None
    steps = args.steps or paper_steps(args.task)
    if args.memory:
        memory = cell_memory(args.task, args.method, args.seeds, steps, overrides, betas)
        print(f"{args.task} {args.method}, {len(betas or [0]) * args.seeds} programs: " +
              ", ".join(f"{k[:-6]} {v / 2**30:.2f} GiB" for k, v in memory.items()))
        return memory
    folder = None if args.progress == "none" else (args.progress or progress_folder(path))
    record = run_cell(args.task, args.method, args.seeds, steps, overrides, args.results, betas,
                      args.time_budget, folder, t_start, args.eval_batch,
                      args.detectors_every_call)
    if record is None:
        return None
    print(f"{args.task} {args.method}: final {record['final_mean']:.1f} ± {record['final_std']:.1f} "
          f"({_seeds(args.seeds)}, {record['env_steps_per_seed']:,} steps, "
          f"{record['gpu_minutes']:.2f} device-minutes on {record['device']})")
    return record


if __name__ == "__main__":
    main()
