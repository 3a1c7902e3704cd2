"""The paper's Fig. 5 grid, one (task, method) cell per call, resumable across sessions.

Each call runs one cell: `--seeds` seeds (default 5) vmapped in one program, for the
paper's budget (20M env steps; 10M for reacher), with the task's preset. It writes
`experiments/results/fig5/<task>__<method>.json`: the learning curve per seed, the
device, the GPU-minutes, the command and the commit. A cell already recorded is
skipped, so the grid fills over many sessions.

    python experiments/fig5.py --task halfcheetah --method agpo-iforest
    python experiments/fig5.py --list                       # what is done, what is left
    python experiments/fig5.py --plot                       # PNG per task, mean ± std over seeds

The same harness runs the robustness study and the beta sweep, each in its own folder:

    python experiments/fig5.py --task halfcheetah --method pofd --demo-mix demo3   # Table 3 -> table3/
    python experiments/fig5.py --task halfcheetah --method agpo-iforest \
        --beta-sweep 0.01,0.03,0.1,0.3,1 --seeds 2       # all betas x seeds in one program -> beta/
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import sys
import time

from provenance import commit

TASKS = ("halfcheetah", "hopper", "reacher", "swimmer", "walker2d", "halfcheetah_sparse",
         "walker2d_sparse", "cartpole_swingup_sparse", "finger_spin")
METHODS = ("ppo", "ppo_bc", "pofd", "rnd", "agpo-iforest", "agpo-ocsvm")
RESULTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results", "fig5")


def cell_path(task: str, method: str, results: str = RESULTS, demo_mix: str = "",
              beta_sweep: str = "") -> str:
    """fig5/<task>__<method>.json; table3/...__<demo mix>.json; beta/<task>__<method>.json."""
    if demo_mix:
        return os.path.join(os.path.dirname(results), "table3",
                            f"{task}__{method}__{demo_mix.replace(',', '-')}.json")
    if beta_sweep:
        return os.path.join(os.path.dirname(results), "beta", f"{task}__{method}.json")
    return os.path.join(results, f"{task}__{method}.json")


def paper_steps(task: str) -> int:
    return 10_000_000 if task == "reacher" else 20_000_000


def run_cell(task, method, seeds, steps, overrides, results, betas=None):
    """One vmapped program: `seeds` seeds, or with `betas`, every beta x `seeds` seeds."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from agpo_jax.config import TrainConfig
    from agpo_jax.methods import build
    from agpo_jax.presets import preset

    name, _, detector = method.partition("-")
    values = dict(preset(task), env=task, method=name, total_steps=steps, **overrides)
    if detector:
        values["detector"] = detector
    config = TrainConfig(**values)
    trainer = build(config)
    keys = jax.random.split(jax.random.PRNGKey(config.seed), seeds)
    hparams = config.hparams()
    if betas:  # programs ordered beta-major: [beta0 seed0, beta0 seed1, ..., beta1 seed0, ...]
        keys = jnp.tile(keys, (len(betas), 1))
        hparams = jax.tree.map(lambda x: jnp.full(keys.shape[0], x), hparams)
        hparams = hparams.replace(bonus_scale=jnp.repeat(jnp.asarray(betas, jnp.float32), seeds))
        in_axes = (0, 0)
    else:
        in_axes = (0, None)
    t0 = time.time()
    train = jax.jit(jax.vmap(trainer.train, in_axes=in_axes)).lower(keys, hparams).compile()
    compile_s = time.time() - t0
    t0 = time.time()
    _, metrics = train(keys, hparams)
    metrics = jax.device_get(metrics)
    train_s = time.time() - t0
    record = {
        "task": task, "method": method, "seeds": seeds, "env_steps_per_seed": int(
            np.asarray(metrics["env_steps"])[0, -1]),
        "steps": np.asarray(metrics["env_steps"])[0].tolist(),
        "task_return": np.asarray(metrics["eval/task_return"]).T.tolist(),  # [evals][seeds]
        "episode_return": np.asarray(metrics["eval/episode_return"]).T.tolist(),
        "final_mean": float(np.mean(metrics["eval/task_return"][:, -1])),
        "final_std": float(np.std(metrics["eval/task_return"][:, -1])),
        "compile_s": compile_s, "train_s": train_s,
        "gpu_minutes": (compile_s + train_s) / 60.0,
        "device": str(jax.devices()[0].device_kind),
        "date": datetime.date.today().isoformat(),
        "command": "python experiments/fig5.py " + " ".join(sys.argv[1:]),
        "commit": commit(),
        "config": config.to_dict(),
    }
    if betas:
        record["beta"] = np.repeat(np.asarray(betas), seeds).tolist()  # per program
        finals = np.asarray(metrics["eval/task_return"])[:, -1].reshape(len(betas), seeds)
        record["final_by_beta"] = {str(b): dict(mean=float(f.mean()), std=float(f.std()))
                                   for b, f in zip(betas, finals)}
    path = cell_path(task, method, results, config.demo_mix, ",".join(map(str, betas or [])))
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path + ".tmp", "w") as f:
        json.dump(record, f, indent=1)
    os.replace(path + ".tmp", path)
    return record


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
            with open(path) as f:
                rec = json.load(f)
            steps = np.array(rec["steps"])
            returns = np.array(rec["task_return"])
            mean, std = returns.mean(1), returns.std(1)
            ax.plot(steps, mean, label=method)
            ax.fill_between(steps, mean - std, mean + std, alpha=0.2)
        ax.set_title(task)
        ax.set_xlabel("env steps")
        ax.set_ylabel("eval return (dense)")
        ax.legend(fontsize=8)
        fig.tight_layout()
        out = os.path.join(results, f"{task}.png")
        fig.savefig(out, dpi=100)
        plt.close(fig)
        written.append(out)
    return written


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", choices=TASKS + ("maze",))
    parser.add_argument("--method", choices=METHODS)
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--steps", type=int, default=None, help="default: the paper's budget")
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                        help="config override (for smoke runs), e.g. --set num_envs=16")
    parser.add_argument("--demo-mix", default="", help="a demo composition, e.g. demo3 (Table 3)")
    parser.add_argument("--beta-sweep", default="", help="comma-separated betas, one program")
    parser.add_argument("--results", default=RESULTS)
    parser.add_argument("--list", action="store_true")
    parser.add_argument("--plot", action="store_true")
    args = parser.parse_args(argv)
    if args.list:
        for task in TASKS:
            done = [m for m in METHODS if os.path.exists(cell_path(task, m, args.results))]
            print(f"{task:26s} done: {', '.join(done) or '-'}")
        return None
    if args.plot:
        for path in plot(args.results):
            print(path)
        return None
    if not (args.task and args.method):
        parser.error("give --task and --method (or --list / --plot)")
    path = cell_path(args.task, args.method, args.results, args.demo_mix, args.beta_sweep)
    if os.path.exists(path):
        print(f"{path} is already recorded; skipping")
        return None
    from agpo_jax.config import parse_assignments
    try:
        overrides = parse_assignments(args.set)
    except ValueError as error:
        parser.error(f"--set: {error}")
    if args.demo_mix:
        overrides["demo_mix"] = args.demo_mix
    betas = [float(b) for b in args.beta_sweep.split(",")] if args.beta_sweep else None
    steps = args.steps or paper_steps(args.task)
    record = run_cell(args.task, args.method, args.seeds, steps, overrides, args.results, betas)
    print(f"{args.task} {args.method}: final {record['final_mean']:.1f} ± {record['final_std']:.1f} "
          f"({args.seeds} seeds, {record['env_steps_per_seed']:,} steps, "
          f"{record['gpu_minutes']:.2f} device-minutes on {record['device']})")
    return record


if __name__ == "__main__":
    main()
