"""How wide the policy grows under each entropy estimate: a short run, then its scale.

Trains one method at the task's preset with `entropy_estimator` set to each of the given
estimates, then reads the trained policies' Gaussian (pre-tanh) mean and scale on the
shipped demo pool's states. A scale far above 1 makes tanh(u) a coin flip between -1 and +1
in each action dimension, whatever the mean: the training rollouts stop following the policy
that is being learned. Writes one JSON record (command, commit, card, date):

    python experiments/entropy_probe.py --env maze --method ppo --seeds 3 --steps 1000000 \\
        --out experiments/results/entropy/maze__ppo.json
"""

from __future__ import annotations

import argparse
import datetime
import os

import numpy as np

from provenance import command, commit, device_kind, write_json


def scale_on_pool(config, state, seeds: int):
    """Per seed: quantiles of the policy's scale and |mean| over the pool's states."""
    import jax

    from agpo_jax import demos, envs
    from agpo_jax.nn import networks, normalizer
    from agpo_jax.trainer.ppo import pieces

    env = envs.make(config.env)
    obs = demos.shipped_pool(config.env, env.observation_size, env.action_size).obs
    policy_apply = pieces(config, env)["policy_apply"]  # the trainer's own network
    out = []
    for seed in range(seeds):
        pick = lambda tree: jax.tree.map(lambda x: x[seed], tree)
        x = normalizer.normalize(pick(state.obs_stats), obs) if config.ppo.normalize_observations \
            else obs
        mean, scale = networks.split_logits(policy_apply(pick(state.params["policy"]), x))
        q = lambda a: {f"q{p}": float(np.quantile(np.asarray(a), p / 100)) for p in (10, 50, 90)}
        out.append({"scale": q(scale), "abs_mean": q(np.abs(mean))})
    return out


def probe(env: str, method: str, estimator: str, seeds: int, steps: int, evals: int, out_dir: str):
    import agpo_jax

    config = agpo_jax.resolve(dict(env=env, method=method, entropy_estimator=estimator,
                                   total_steps=steps, num_evals=evals))
    curve = []
    record = lambda s, m: curve.append(dict(
        step=int(s), entropy=np.asarray(m["train/entropy"]).tolist(),
        task_return=np.asarray(m["eval/task_return"]).tolist()))
    result = agpo_jax.train(config, progress_fn=record, seeds=seeds,
                            out=os.path.join(out_dir, f"{env}_{method}_{estimator}"))
    return dict(curve=curve, policy=scale_on_pool(config, result.state, seeds))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="maze")
    parser.add_argument("--method", default="ppo")
    parser.add_argument("--estimators", default="rollout,resample")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--steps", type=int, default=1_000_000)
    parser.add_argument("--evals", type=int, default=5)
    parser.add_argument("--runs", default="runs/entropy_probe", help="the runs' folders")
    parser.add_argument("--out", required=True, help="the JSON record")
    args = parser.parse_args(argv)
    if os.path.exists(args.out):
        parser.error(f"--out {args.out} exists; give another path")
    from agpo_jax.config import ENTROPY_ESTIMATORS
    estimators = args.estimators.split(",")
    unknown = [e for e in estimators if e not in ENTROPY_ESTIMATORS]
    if unknown:
        parser.error(f"--estimators: {', '.join(unknown)} not in {', '.join(ENTROPY_ESTIMATORS)}")
    if args.seeds < 1 or args.steps < 1:
        parser.error("--seeds and --steps must be positive")
    record = dict(env=args.env, method=args.method, seeds=args.seeds, steps=args.steps,
                  command=command("experiments/entropy_probe.py"),
                  commit=commit(), device=device_kind(),
                  date=datetime.date.today().isoformat(), by_estimator={})
    for estimator in estimators:
        record["by_estimator"][estimator] = probe(args.env, args.method, estimator, args.seeds,
                                                  args.steps, args.evals, args.runs)
        policy = record["by_estimator"][estimator]["policy"]
        medians = ", ".join(f"{p['scale']['q50']:.2f}" for p in policy)
        final = np.mean(record["by_estimator"][estimator]["curve"][-1]["entropy"])
        print(f"{estimator}: scale median per seed {medians}; final entropy estimate {final:.1f}")
    write_json(args.out, record)
    print(args.out)


if __name__ == "__main__":
    main()
