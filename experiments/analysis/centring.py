"""Whether kept cartpole policies bring a pole balanced off the centre back to it.

    python experiments/analysis/centring.py POLICY_FILES ... [--starts=-1,-0.5,0.5,1] \\
        [--steps 500] [--sample] [--json OUT]

Every policy of each file (fig5's `<cell>_policies.npz`, make_demos' sources) starts with
the pole upright and at rest and the cart at rest at each of `--starts` (metres from the
centre), and acts with its mean action (`--sample`: actions drawn, as in training) for
`--steps` steps. The sparse swing-up pays only
while the cart is within 0.25 of the centre, so a policy that has learned it carries a
balanced pole into that band; one that has learned to balance alone keeps it where it
starts. Per policy and start, over the last half of the steps: the share in the reward's
region and upright, and the cart's mean position. Each start ends as

- "centres": in the reward's region on at least half of those steps;
- "holds off the centre": upright on at least half of them, and not "centres";
- "drops": neither.

Per file: the count of each outcome over its (policy, start) pairs.
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import Dict, List

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "experiments"))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from provenance import cpu_provenance, write_json  # noqa: E402
from motion import (CART_BAND, COS, COS_BAND, X, check_cartpole_files, labels,  # noqa: E402
                    stacked_policy)

OUTCOMES = ("centres", "holds off the centre", "drops")


def balanced_starts(env, positions: np.ndarray):
    """Env states [S]: the pole upright and at rest, the cart at rest at each position."""
    import jax
    import jax.numpy as jnp
    from mujoco import mjx

    from agpo_jax.envs.base import from_backend

    task = env.playground_env
    states = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(0), len(positions)))

    def place(physics, x):
        data = physics.data
        qpos = jnp.zeros_like(data.qpos).at[task._slider_qposadr].set(x)  # hinge 0: upright
        data = mjx.forward(task.mjx_model, data.replace(qpos=qpos, qvel=jnp.zeros_like(data.qvel)))
        return physics.replace(data=data, obs=task._get_obs(data, physics.info))

    return from_backend(jax.vmap(place)(states.physics, jnp.asarray(positions, jnp.float32)))


def run(path: str, positions: np.ndarray, steps: int, sample: bool = False) -> np.ndarray:
    """Observations [steps + 1, policies, starts, obs] of every policy from every start
    (mean actions, or with `sample` actions drawn as the training rollouts draw them)."""
    import jax

    from agpo_jax import envs

    header, count, policy = stacked_policy(path, len(positions))
    env = envs.make(header["env"])
    start = balanced_starts(env, np.tile(positions, count))

    @jax.jit
    def play(state):
        def step(state, key):
            action = policy(state.obs, key) if sample else policy(state.obs)
            state = jax.vmap(env.step)(state, action)
            return state, state.obs
        keys = jax.random.split(jax.random.PRNGKey(1), steps)
        return jax.lax.scan(step, state, keys)[1]

    path_obs = np.concatenate([np.asarray(start.obs)[None], np.asarray(play(start))])
    return path_obs.reshape((steps + 1, count, len(positions), -1))


def outcome(observations: np.ndarray) -> Dict:
    """One start's observations [T + 1, obs]: its measures over the last half, and outcome."""
    late = observations[observations.shape[0] // 2:]
    upright = late[:, COS] > COS_BAND
    rewarded = upright & (np.abs(late[:, X]) < CART_BAND)
    row = dict(rewarded=float(rewarded.mean()), upright=float(upright.mean()),
               cart=float(late[:, X].mean()))
    row["outcome"] = ("centres" if row["rewarded"] >= 0.5 else
                      "holds off the centre" if row["upright"] >= 0.5 else "drops")
    return row


def measure(path: str, positions: np.ndarray, steps: int, sample: bool = False) -> List[Dict]:
    from agpo_jax.demos import policies
    names = [s.get("name", str(k + 1)) for k, s in enumerate(policies.read_header(path)["sources"])]
    observations = run(path, positions, steps, sample)
    return [dict(file=path, policy=k + 1, name=names[k], start=float(x),
                 **outcome(observations[:, k, j]))
            for k in range(observations.shape[1]) for j, x in enumerate(positions)]


def summary(rows: List[Dict]) -> str:
    lines = ["| file | policies | starts | " + " | ".join(OUTCOMES) + " |",
             "|---|---:|---:|" + "---:|" * len(OUTCOMES)]
    names = labels(r["file"] for r in rows)
    for path, name in names.items():
        mine = [r for r in rows if r["file"] == path]
        counts = [sum(r["outcome"] == o for r in mine) for o in OUTCOMES]
        lines.append(f"| {name} | {len({r['policy'] for r in mine})} | {len(mine)} | "
                     + " | ".join(map(str, counts)) + " |")
    return "\n".join(lines)


def main(argv=None) -> List[Dict]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("files", nargs="+", help="policy files (.npz)")
    parser.add_argument("--starts", default="-1,-0.5,0.5,1",
                        help="cart positions to start from, comma-separated (metres)")
    parser.add_argument("--steps", type=int, default=500)
    parser.add_argument("--sample", action="store_true", help="drawn actions, as in training")
    parser.add_argument("--json", default=None, metavar="FILE", help="write the rows here too")
    args = parser.parse_args(argv)
    try:
        positions = np.array([float(x) for x in args.starts.split(",")])
    except ValueError:
        parser.error(f"--starts takes comma-separated numbers, not {args.starts!r}")
    if args.steps < 2:
        parser.error("--steps must be at least 2")
    check_cartpole_files(parser, args.files)
    rows = [row for path in args.files
            for row in measure(path, positions, args.steps, args.sample)]
    print(summary(rows))
    if args.json:
        write_json(args.json, {**cpu_provenance("experiments/analysis/centring.py", argv),
                               "starts": positions.tolist(), "steps": args.steps,
                               "sample": args.sample, "rows": rows})
    return rows


if __name__ == "__main__":
    main()
