"""Multi-GPU scaling of bench_train's agpo-iforest configuration, or of its ppo.

For each device count N (1, 2, 4, ... up to the local devices) and each layout:
  env    the env batch sharded: N x num_envs envs in one seed, each device steps num_envs;
  seeds  the seeds sharded: N seeds, one per device, each with num_envs envs.
Both are weak scaling (the work per device stays the same), so

    efficiency(N) = steps/s on N devices / (N x steps/s on 1 device)

with the 1-device run of the same layout as the base. One chunk of `--steps` env steps
per seed is timed after compile.

    python experiments/bench_multigpu.py --out experiments/results/bench_multigpu.md
    XLA_FLAGS=--xla_force_host_platform_device_count=4 python experiments/bench_multigpu.py --tiny
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import sys
import time

from provenance import command, commit, device_kind


METHODS = ("agpo-iforest", "ppo")  # labels as in fig5 (agpo_jax.methods.method_fields)


def measure(env_name, steps, tiny, n_devices, layout, method="agpo-iforest"):
    import jax

    from agpo_jax import parallel
    from agpo_jax.methods import build, method_fields

    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from bench_train import _config

    base = _config(env_name, steps, tiny, **method_fields(method))
    if layout == "env":
        scale = n_devices
        config = base.replace(num_envs=base.ppo.num_envs * scale, batch_size=base.ppo.batch_size * scale,
                              buffer_insert=base.agpo.buffer_insert * scale)
        seeds = 1
    else:
        config, seeds = base, n_devices
    parallel.check_layout(n_devices, layout, config.ppo.num_envs, seeds)
    trainer = build(config)
    mesh = parallel.make_mesh(n_devices)
    hparams = parallel.replicate(config.hparams(), mesh)
    keys = jax.random.split(jax.random.PRNGKey(0), seeds)
    init = jax.jit(jax.vmap(trainer.init, in_axes=(0, None)))
    chunk = jax.jit(jax.vmap(trainer.step, in_axes=(0, None)))
    t = time.time()
    state = parallel.place_state(init(keys, hparams), mesh, layout)
    compiled = chunk.lower(state, hparams).compile()
    jax.block_until_ready(state)
    compile_s = time.time() - t
    t = time.time()
    state, metrics, _ = compiled(state, hparams)
    jax.block_until_ready(metrics)
    elapsed = time.time() - t
    return dict(devices=n_devices, layout=layout, seeds=seeds, envs_per_seed=config.ppo.num_envs,
                steps_per_s=seeds * config.steps_per_eval / elapsed, compile_s=compile_s,
                wall_s=elapsed)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="halfcheetah")
    parser.add_argument("--steps", type=int, default=2_000_000, help="env steps per seed")
    parser.add_argument("--devices", default=None, help="device counts, e.g. 1,2,4 (default: 1, 2, 4.. up to all)")
    parser.add_argument("--layouts", default="env,seeds")
    parser.add_argument("--tiny", action="store_true", help="CPU smoke: the maze, a few updates")
    parser.add_argument("--method", default="agpo-iforest", choices=METHODS)
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    import jax

    if args.tiny and args.env == "halfcheetah":
        args.env, args.steps = "maze", 640
    available = len(jax.devices())
    counts = [int(c) for c in args.devices.split(",")] if args.devices else \
        [n for n in (1, 2, 4, 8) if n <= available]
    rows = []
    for layout in args.layouts.split(","):
        for n in counts:
            row = measure(args.env, args.steps, args.tiny, n, layout, args.method)
            base = next(r for r in rows + [row] if r["layout"] == layout and r["devices"] == 1) \
                if 1 in counts else None
            row["efficiency"] = row["steps_per_s"] / (n * base["steps_per_s"]) if base else None
            rows.append(row)
            print(json.dumps(row), flush=True)
    device = device_kind()
    lines = [f"# bench_multigpu: {args.env}, {args.method}, {args.steps:,} env steps per seed", "",
             f"- devices: {available} x {device}", f"- date: {datetime.date.today().isoformat()}",
             f"- commit: {commit()}",
             f"- command: `{command('experiments/bench_multigpu.py', argv)}`",
             "- weak scaling: each device keeps the 1-device work (env: N x the envs in one seed; "
             "seeds: N seeds)", "",
             "| layout | devices | seeds x envs | env steps/s | compile s | efficiency |",
             "|---|---:|---:|---:|---:|---:|"]
    for r in rows:
        eff = f"{r['efficiency']:.2f}" if r["efficiency"] is not None else "n/a"
        lines.append(f"| {r['layout']} | {r['devices']} | {r['seeds']} x {r['envs_per_seed']} | "
                     f"{r['steps_per_s']:,.0f} | {r['compile_s']:.1f} | {eff} |")
    table = "\n".join(lines) + "\n"
    print(table)
    if args.out:
        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        with open(args.out, "w") as f:
            f.write(table)
    return rows


if __name__ == "__main__":
    main()
