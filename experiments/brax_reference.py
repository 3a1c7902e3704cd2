"""Brax's own PPO on our task presets: its learning curve, one seed after another.

The reference in ../shared/DEVICE.md is one run of `brax.training.agents.ppo.train` on
halfcheetah (738 at 4.3M steps, 3773 at 8.5M, 4788 at 12.8M, 5230 at 17.0M). This script
runs the same trainer with the same settings (our preset's, which copy the reference's)
on other seeds, so that our 3-seed mean can be set beside Brax's own spread.

    python experiments/brax_reference.py --seeds 1,2 --steps 8500000 --num-evals 4 \\
        --out experiments/results/brax_reference.json

Brax's PPO does not vmap seeds, so the seeds run one after the other, each with its own
compile. The record (JSON, rewritten after every eval) holds each seed's curve: env steps,
eval return, and the wall time since that seed's start.
"""

from __future__ import annotations

import argparse
import datetime
import time

from provenance import command, commit, device_kind, write_json


def shim_device_put_replicated():
    """Brax's PPO calls jax.device_put_replicated, which jax 0.10 removed (../shared/DEVICE.md)."""
    import jax
    import jax.numpy as jnp
    if not hasattr(jax, "device_put_replicated"):
        jax.device_put_replicated = lambda x, devices: jax.pmap(lambda _: x)(jnp.arange(len(devices)))


def brax_ppo_train(config, num_evals: int, progress_fn):
    """Runs brax.training.agents.ppo.train with a TrainConfig's PPO settings.

    Passes what both trainers share: the batch shape, the coefficients, the seed, the
    episode length and observation normalisation. Brax keeps its own defaults for the rest
    (clip 0.3, GAE lambda 0.95, Adam without gradient clipping, its default networks),
    which our halfcheetah preset copies. Returns Brax's (make_policy, params, metrics)."""
    shim_device_put_replicated()
    from brax import envs as brax_envs
    from brax.training.agents.ppo import train as brax_ppo

    env = brax_envs.get_environment(config.env, backend="mjx")
    return brax_ppo.train(
        environment=env, num_timesteps=config.total_steps, num_evals=num_evals,
        reward_scaling=config.ppo.reward_scaling, episode_length=config.episode_length or 1000,
        normalize_observations=config.ppo.normalize_observations, action_repeat=1,
        unroll_length=config.ppo.unroll_length, num_minibatches=config.ppo.num_minibatches,
        num_updates_per_batch=config.ppo.update_epochs, discounting=config.ppo.discounting,
        learning_rate=config.ppo.learning_rate, entropy_cost=config.ppo.entropy_cost,
        clipping_epsilon=config.ppo.clip_epsilon, gae_lambda=config.ppo.gae_lambda,
        num_envs=config.ppo.num_envs, batch_size=config.ppo.batch_size, seed=config.seed,
        num_eval_envs=config.num_eval_envs, progress_fn=progress_fn)


def reference_config(env: str, steps: int, seed: int, changes=None):
    from agpo_jax.config import TrainConfig
    from agpo_jax.presets import preset
    return TrainConfig(**dict(preset(env), env=env, total_steps=steps, seed=seed, **(changes or {})))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="halfcheetah")
    parser.add_argument("--seeds", default="1", help="comma-separated seeds, run in turn")
    parser.add_argument("--steps", type=int, default=20_000_000, help="env steps per seed")
    parser.add_argument("--num-evals", type=int, default=5,
                        help="Brax's num_evals (the first is at step 0)")
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                        help="a change to the preset, among the fields passed to Brax")
    parser.add_argument("--out", required=True, help="the JSON record")
    args = parser.parse_args(argv)
    from agpo_jax.config import parse_assignments
    try:
        seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    except ValueError:
        parser.error(f"--seeds: expected comma-separated integers, got {args.seeds!r}")
    if not seeds:
        parser.error("--seeds: no seed given")
    if args.num_evals < 2:
        parser.error("--num-evals: at least 2 (Brax's first eval is at step 0)")
    try:
        changes = parse_assignments(args.set)
        configs = [reference_config(args.env, args.steps, seed, changes) for seed in seeds]
    except ValueError as error:
        parser.error(str(error))

    record = {"env": args.env, "steps": args.steps, "device": device_kind(),
              "date": datetime.date.today().isoformat(), "commit": commit(),
              "command": command("experiments/brax_reference.py", argv),
              "changes": args.set, "seeds": {}}

    for seed, config in zip(seeds, configs):
        curve = record["seeds"][str(seed)] = []
        start = time.time()

        def progress(step, metrics, curve=curve, start=start, seed=seed):
            point = {"env_steps": int(step), "wall_s": round(time.time() - start, 1),
                     "eval_return": float(metrics.get("eval/episode_reward", float("nan")))}
            if "training/sps" in metrics:
                point["train_sps"] = float(metrics["training/sps"])
            curve.append(point)
            print(f"seed {seed}: {point}", flush=True)
            write_json(args.out, record)

        brax_ppo_train(config, args.num_evals, progress)
    return record


if __name__ == "__main__":
    main()
