"""Where AGPO's demo term pays on sparse cartpole: 1 - A_d(s, a) on the reward's steps and off them.

    python experiments/analysis/demo_likeness.py AGPO_RECORD.json [POLICY_FILES ...] \\
        [--episodes 10] [--json OUT]

A_d is fitted as the AGPO cell of AGPO_RECORD fitted it (agpo_jax.bonuses.agpo: the record's
detector, demo set, inputs and calibration; the fit's key is fixed here, so the forest's
trees are others than the run's). Every policy of the record's own policy file, then of each
POLICY_FILE (a PPO cell's, the demo sources; named by file, with its count of policies), plays `--episodes` episodes with its mean
action (experiments/analysis/motion.py), and each live step (s, a, s') is "rewarded" when s'
lies in the sparse reward's region (the pole within cos θ > 0.995 of upright and the cart
within 0.25 of the centre, where Playground's sparse task pays 1). Per policy file:

- rewarded: the share of live steps that are rewarded;
- 1 - A_d on the rewarded steps and on the others, averaged over the file's policies' steps,
  and the difference of the two per policy that has both kinds of step (mean ± std);
- the same two for the record's demo set, its own pairs split the same way (by the next
  observation of each pair in its trajectory).

A_q, the other factor of the bonus, depends on the states the run had visited when it was
last refitted, which no record keeps, so it is not measured here; the fig5 records'
`bonus/on_rewarded_steps` and `bonus/off_rewarded_steps` hold the whole bonus during training.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from typing import Dict, List

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "experiments"))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from provenance import cpu_provenance, write_json  # noqa: E402
from motion import (CART_BAND, COS, COS_BAND, X, add_playback_arguments,  # noqa: E402
                    check_cartpole_files, parse_playback, play)


def in_reward_region(observations: np.ndarray) -> np.ndarray:
    """Whether each cartpole observation [..., 5] lies where the sparse task pays."""
    return (observations[..., COS] > COS_BAND) & (np.abs(observations[..., X]) < CART_BAND)


def split(likeness: np.ndarray, rewarded: np.ndarray, live: np.ndarray) -> Dict[str, float]:
    """Mean 1 - A_d over the live steps with and without the reward, and the rewarded share."""
    on, off = live & rewarded, live & ~rewarded
    mean = lambda mask: float(likeness[mask].mean()) if mask.any() else float("nan")
    return {"rewarded": float(on.sum() / max(live.sum(), 1)), "steps": int(live.sum()),
            "on_reward": mean(on), "off_reward": mean(off)}


def demo_detector(record: dict):
    """(config, 1 - A_d as a function of (obs, action) arrays) of the record's AGPO cell."""
    import jax
    import jax.numpy as jnp

    from agpo_jax import envs
    from agpo_jax.bonuses import agpo
    from agpo_jax.demos import resolve_demos
    from agpo_jax.resolve import resolve

    config = resolve(record["config"])
    env = envs.make(config.env)
    demos = resolve_demos(config, env.observation_size, env.action_size)
    rows, weight, demo_input = agpo.demo_inputs(
        config, np.concatenate([demos.obs, demos.action], axis=1), env.observation_size)
    detector = agpo.make_detector(config)
    fitted = agpo.fit_standardized(detector, jax.random.PRNGKey(0), rows,
                                   calibrate=config.agpo.calibrate_scores, column_weight=weight)
    score = jax.jit(lambda obs, action: 1.0 - agpo.score_standardized(
        detector, fitted, demo_input(jnp.asarray(obs), jnp.asarray(action))))
    return config, demos, lambda obs, action: np.asarray(score(obs, action))


def demo_rows(demos, likeness) -> Dict[str, float]:
    """The demo set's own pairs: a pair is rewarded when the next observation of its
    trajectory lies in the region (a trajectory's last pair has none and is left out)."""
    same = demos.trajectory[1:] == demos.trajectory[:-1]
    rewarded = np.r_[in_reward_region(demos.obs[1:]) & same, False]
    live = np.r_[same, False]
    return split(likeness(demos.obs, demos.action), rewarded, live)


def measure(path: str, likeness, episodes: int, seed: int) -> Dict[str, float]:
    """The file's policies play; their live steps pooled, and the on - off difference of each
    policy that reaches the region (motion.play's arrays)."""
    _, _, observations, alive, actions = play(path, episodes, False, seed, with_actions=True)
    # step t takes obs[t] to obs[t + 1]; it is live when alive[t + 1] (alive before step t)
    obs, live = observations[:-1], alive[1:] > 0
    rewarded = in_reward_region(observations[1:])
    scored = likeness(obs.reshape(-1, obs.shape[-1]),
                      actions[:-1].reshape(-1, actions.shape[-1])).reshape(live.shape)
    each = [split(scored[:, k], rewarded[:, k], live[:, k]) for k in range(live.shape[1])]
    gaps = [r["on_reward"] - r["off_reward"] for r in each if r["rewarded"] > 0 and r["rewarded"] < 1]
    return dict(split(scored, rewarded, live), policies=len(each), reaching=len(gaps),
                gap_mean=float(np.mean(gaps)) if gaps else float("nan"),
                gap_std=float(np.std(gaps)) if gaps else float("nan"))


def table(rows: List[Dict]) -> str:
    lines = ["| policies | steps | rewarded | 1 - A_d on rewarded steps | 1 - A_d elsewhere | "
             "on - off, per policy reaching the region |", "|---|---:|---:|---:|---:|---:|"]
    for r in rows:
        gap = (f"{r['gap_mean']:+.3f} ± {r['gap_std']:.3f} ({r['reaching']} of {r['policies']})"
               if "gap_mean" in r else "")
        lines.append(f"| {r['name']} | {r['steps']:,} | {100 * r['rewarded']:.1f}% | "
                     f"{r['on_reward']:.3f} | {r['off_reward']:.3f} | {gap} |")
    return "\n".join(lines)


def read_agpo_cartpole_record(parser, path: str) -> dict:
    """An AGPO cell's fig5 record on a cartpole task, or one parser error saying what it is."""
    if not os.path.exists(path):
        parser.error(f"{path} does not exist")
    with open(path) as f:
        record = json.load(f)
    if not str(record.get("method", "")).startswith("agpo"):
        parser.error(f"{path} is a {record.get('method')} cell; give an AGPO cell's record")
    if not record["config"]["env"].startswith("cartpole"):
        parser.error(f"{path} is on {record['config']['env']}; this reads cartpole only")
    return record


def main(argv=None) -> List[Dict]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("record", help="an AGPO cell's fig5 record (.json) on a cartpole task")
    parser.add_argument("files", nargs="*", help="more policy files (.npz) to score")
    add_playback_arguments(parser)
    args = parse_playback(parser, argv)
    check_cartpole_files(parser, args.files)
    record = read_agpo_cartpole_record(parser, args.record)
    from agpo_jax.demos import policies
    # a record made before fig5 kept final policies has none of its own
    own = [os.path.join(os.path.dirname(args.record), record["policies"])] if record.get("policies") else []
    config, demos, likeness = demo_detector(record)
    files = own + args.files
    names = {p: f"{os.path.basename(p)} ({len(policies.read_header(p)['sources'])})" for p in files}
    rows = [dict(name=f"the demo set ({demos.num_trajectories} trajectories)",
                 **demo_rows(demos, likeness))]
    rows += [dict(name=names[p], file=p, **measure(p, likeness, args.episodes, args.seed))
             for p in files]
    print(f"A_d: {config.agpo.detector} on {config.agpo.demo_inputs}, "
          f"{'calibrated' if config.agpo.calibrate_scores else 'raw'} scores, "
          f"the demos of {record['demos']['file']}")
    print(table(rows))
    if args.json:
        write_json(args.json, {
            **cpu_provenance("experiments/analysis/demo_likeness.py", argv),
            "record": args.record, "detector": config.agpo.detector, "demos": record["demos"],
            "episodes": args.episodes, "seed": args.seed, "rows": rows})
    return rows


if __name__ == "__main__":
    main()
