"""Reload the source policies shipped with a pool and check that they reproduce its returns.

    python experiments/reload_check.py --tasks cartpole_swingup,reacher --episodes 20 --out DIR

Without `--tasks` it checks every task whose pool ships source policies. For each task,
every source in `agpo_jax/data/<task>_sources.npz` is loaded with
`agpo_jax.demos.policies.load_policy` and rolls out `--episodes` fresh deterministic
episodes, with the task's preset episode length, in one compiled program. A source
passes when its fresh mean return lies within 3 standard errors of the mean recorded in
the file (make_demos runs the same check right after it writes a pool). The results go
to `<out>/reload_check.json` with the device, date, command and commit.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import sys
import time

from provenance import commit, device_kind


def check_task(task: str, episodes: int, seed: int) -> dict:
    import jax

    from agpo_jax import demos, envs
    from agpo_jax.config import TrainConfig
    from agpo_jax.demos import collect, policies
    from agpo_jax.presets import preset

    path = demos.sources_path(task)
    header = policies.read_header(path)
    config = TrainConfig(**{**preset(task), "env": task, "method": "ppo"})
    env = envs.make(task)
    episode_length = config.episode_length or env.episode_length
    collector = collect.make_collector(env, policies.policy_act(header), episodes, episode_length)
    t = time.time()
    checks = policies.reload_check(path, collector, jax.random.PRNGKey(seed), episodes)
    return dict(task=task, sources_file=os.path.relpath(path), episodes=episodes,
                episode_length=episode_length, wall_s=time.time() - t, checks=checks,
                made_on=dict(device=header.get("device"), commit=header.get("commit")))


def shipped_tasks() -> list[str]:
    """The tasks whose own source policies ship (a sparse task without a pool of its own
    learns from its dense task's, which is checked as the dense task's)."""
    from agpo_jax import demos
    return sorted(task for task in demos.DEFAULT_MIX if demos.pool_name(task) == task
                  and os.path.exists(demos.sources_path(task)))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tasks", default="",
                        help="comma-separated tasks whose pools ship source policies (default: all)")
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=7, help="for fresh episodes, unlike make_demos'")
    parser.add_argument("--out", default=None, help="folder for reload_check.json")
    args = parser.parse_args(argv)
    if args.episodes < 2:
        parser.error("--episodes must be at least 2 (a standard error needs two)")
    from agpo_jax import demos
    from agpo_jax.demos import policies
    tasks = args.tasks.split(",") if args.tasks else shipped_tasks()
    for task in tasks:
        if not os.path.exists(demos.sources_path(task)):
            parser.error(f"--tasks: no source policies ship for {task!r} "
                         f"({demos.sources_path(task)} is missing)")
    device = device_kind()
    results = []
    for task in tasks:
        result = check_task(task, args.episodes, args.seed)
        results.append(result)
        for check in result["checks"]:
            print(f"{task}: {policies.describe_check(check)}", flush=True)
    record = dict(device=device, date=datetime.date.today().isoformat(), commit=commit(),
                  command="python experiments/reload_check.py " + " ".join(sys.argv[1:] if argv is None else argv),
                  results=results)
    if args.out:
        os.makedirs(args.out, exist_ok=True)
        with open(os.path.join(args.out, "reload_check.json"), "w") as f:
            json.dump(record, f, indent=2)
    return record


if __name__ == "__main__":
    main()
