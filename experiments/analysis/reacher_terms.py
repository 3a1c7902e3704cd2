"""Where a reacher policy's return goes: the distance term, the control term, the approach.

    python experiments/analysis/reacher_terms.py \\
        experiments/results/presets/sweep_reacher_20_evals/brax/reacher__ppo_policies.npz \\
        --episodes 10 --scales 0.5,1,1.5,2,3 --json FILE

Brax's reacher pays -|tip - target| - |a|^2 a step (the observation's last three entries
are tip - target), over the preset's 50-step episodes. Every policy of each file plays
`--episodes` episodes with its mean action, and per file this reports the return, its two
terms, the tip's distance to the target and |a| at a few steps of the episode. Then the
same policies play with their actions multiplied by each of `--scales` (clipped to the
action range): if no scale pays more than 1, a policy is at the best size of its own
actions, and a faster approach (larger torques) costs as much control as it saves distance.
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import Dict

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "experiments"))

from provenance import cpu_provenance, write_json  # noqa: E402

EPISODE = 50               # the reacher preset's episode length (Gym's Reacher-v2)
AT = (0, 5, 10, 20, 30, 50)  # steps at which the distance and |a| are reported


def terms(obs: np.ndarray, actions: np.ndarray) -> Dict:
    """obs [T + 1, N, obs], actions [T + 1, N, act] (the action at each observation) of N
    episodes: the mean over episodes of each reward term's sum, and at the steps AT the mean
    distance and the mean |a| (over episodes and joints). Step t's reward reads the
    observation after its action."""
    distance = np.linalg.norm(obs[..., -3:], axis=-1)   # [T + 1, N]
    control = (actions ** 2).sum(-1)                      # [T + 1, N]
    steps = [t for t in AT if t < len(distance)]
    return {"distance_term": -float(distance[1:].sum(0).mean()),
            "control_term": -float(control[:-1].sum(0).mean()),
            "distance_at": {str(t): float(distance[t].mean()) for t in steps},
            "abs_action_at": {str(t): float(np.abs(actions[t]).mean()) for t in steps}}


def play(path: str, episodes: int, seed: int, scale: float = 1.0):
    """Every policy of the file, `episodes` episodes each, its mean action times `scale`:
    (returns [P, E], observations [T + 1, P * E, obs], actions [T + 1, P * E, act])."""
    import jax
    import jax.numpy as jnp

    from agpo_jax.play import rollout
    from motion import stacked_policy

    _, count, policy = stacked_policy(path, episodes)
    scaled = lambda obs, key=None: jnp.clip(scale * policy(obs), -1.0, 1.0)
    returns, obs, _ = rollout("reacher", scaled, count * episodes, jax.random.PRNGKey(seed),
                              episode_length=EPISODE)
    actions = np.asarray(jax.jit(jax.vmap(scaled))(obs))
    return np.asarray(returns).reshape(count, episodes), np.asarray(obs), actions


def measure(path: str, episodes: int, seed: int, scales) -> Dict:
    returns, obs, actions = play(path, episodes, seed)
    row = {"file": os.path.relpath(path, ROOT), "return": float(returns.mean()),
           "return_by_policy": returns.mean(1).tolist(), **terms(obs, actions)}
    # scale 1 is the play above (the same policies, seed and actions)
    row["return_at_scale"] = {str(s): row["return"] if s == 1 else
                              float(play(path, episodes, seed, s)[0].mean()) for s in scales}
    return row


def main(argv=None) -> None:
    from motion import add_playback_arguments, check_policy_files, parse_playback

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("files", nargs="+", help="reacher policy files (.npz)")
    parser.add_argument("--scales", default="0.5,1,1.5,2,3",
                        help="comma-separated factors for the policies' actions")
    add_playback_arguments(parser)
    args = parse_playback(parser, argv)
    try:
        scales = [float(s) for s in args.scales.split(",")]
    except ValueError:
        parser.error(f"--scales {args.scales!r}: give numbers separated by commas")
    if not all(s > 0 for s in scales):
        parser.error(f"--scales {args.scales!r}: every factor must be above 0")
    check_policy_files(parser, args.files, "reacher", "reacher")
    rows = [measure(path, args.episodes, args.seed, scales) for path in args.files]
    for row in rows:
        print(f"{row['file']}: return {row['return']:.2f} = distance {row['distance_term']:.2f}"
              f" + control {row['control_term']:.2f}; distance at steps "
              + ", ".join(f"{t}: {d:.3f}" for t, d in row["distance_at"].items())
              + "; return with actions x " + ", ".join(f"{s}: {r:.2f}"
                                                       for s, r in row["return_at_scale"].items()))
    if args.json:
        write_json(args.json, {**cpu_provenance("experiments/analysis/reacher_terms.py", argv),
                               "episodes": args.episodes, "seed": args.seed, "rows": rows})


if __name__ == "__main__":
    main()
