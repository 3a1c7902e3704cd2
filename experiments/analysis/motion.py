"""How kept cartpole policies move: do they balance at the top, or swing through it?

    python experiments/analysis/motion.py \\
        experiments/results/contenders_u4/seeds25/cartpole_swingup_sparse__ppo_policies.npz \\
        "DIR/beta/cartpole_swingup_sparse__agpo-ocsvm_policies.npz" --episodes 10 [--sample]

Each file is a policy file (fig5's `<cell>_policies.npz`, make_demos' sources); every policy
in it plays `--episodes` episodes of its task (the mean action, or drawn actions with
`--sample`). The sparse swing-up pays 1 a step while the pole is within cos θ > 0.995 of
upright and the cart within 0.25 of the centre (Playground's cartpole), so a policy that
gets near the reward without holding it either passes the top without stopping (many
passes, high angular speed there, short dwells) or balances off the centre (upright steps
that are not rewarded). Per policy, over its episodes' live steps:

- return: the sparse task return a episode;
- upright: share of steps with the pole in the reward's angle band;
- off-centre: share of steps upright with the cart outside the reward's band;
- passes: entries into the angle band an episode;
- longest: the longest stay in the band, in steps (mean over episodes);
- speed at top: mean |dθ/dt| over upright steps (rad/s).

A policy "balances" when its longest stay is at least `HOLD` steps, "holds briefly" when it
is `BRIEF` to `HOLD` steps (up, then down again), and "swings through" when it enters the
band at least `PASSES` times an episode without staying `BRIEF` steps.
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

from provenance import cpu_provenance, write_json  # noqa: E402

COS_BAND = 0.995   # Playground's _ANGLE_COSINE_RANGE lower end
CART_BAND = 0.25   # Playground's _CART_RANGE half-width
HOLD = 100         # steps: a stay this long is a balance (a tenth of an episode)
BRIEF = 20         # steps: a stay this long that ends is a failed balance, not a pass
PASSES = 3         # entries an episode: fewer is not a swing-through pattern
# Playground cartpole observation: [cart x, cos θ, sin θ, dx/dt, dθ/dt] (one pole).
X, COS, THETA_DOT = 0, 1, 4


def _longest_run(flags: np.ndarray) -> int:
    best = run = 0
    for flag in flags:
        run = run + 1 if flag else 0
        best = max(best, run)
    return best


def motion(observations: np.ndarray, alive: np.ndarray) -> Dict[str, float]:
    """The measures above from one policy's observations [T + 1, E, 5] and alive [T + 1, E]."""
    live = alive > 0
    upright = (observations[..., COS] > COS_BAND) & live
    centred = np.abs(observations[..., X]) < CART_BAND
    entries = upright[1:] & ~upright[:-1]
    speed = np.abs(observations[..., THETA_DOT])[upright]
    longest = [_longest_run(upright[:, e]) for e in range(upright.shape[1])]
    steps = max(int(live.sum()), 1)
    return {"upright": float(upright.sum() / steps),
            "off_centre": float((upright & ~centred).sum() / steps),
            "passes": float(entries.sum(axis=0).mean() + upright[0].mean()),
            "longest": float(np.mean(longest)),
            "speed_at_top": float(speed.mean()) if speed.size else float("nan")}


def pattern(row: Dict[str, float]) -> str:
    if row["longest"] >= HOLD:
        return "balances" + (" off-centre" if row["off_centre"] > 0.5 * row["upright"] else "")
    if row["longest"] >= BRIEF:
        return "holds briefly"
    if row["passes"] >= PASSES:
        return "swings through"
    return "stays below" if row["upright"] == 0 else "touches the top"


def stacked_policy(path: str, per_policy: int):
    """(header, count, policy) for every policy of the file in one function: their
    parameters are stacked, and policy(obs [count * per_policy, ...], key=None) lets each
    act on its own block of `per_policy` rows (mean actions, or drawn with a key)."""
    import jax
    import jax.numpy as jnp

    from agpo_jax.demos import policies

    header = policies.read_header(path)
    count = len(header["sources"])
    loaded = [policies.load_policy(path, i) for i in range(count)]
    stacked = jax.tree.map(lambda *x: jnp.stack(x), *[(p.params, p.obs_stats) for p in loaded])
    act = jax.vmap(policies.policy_act(header))

    def policy(obs, key=None):
        blocks = obs.reshape((count, per_policy) + obs.shape[1:])
        acted = (act(stacked, blocks) if key is None
                 else act(stacked, blocks, jax.random.split(key, count)))
        return acted.reshape((count * per_policy,) + acted.shape[2:])

    return header, count, policy


def play(path: str, episodes: int, sample: bool, seed: int, with_actions: bool = False):
    """Every policy of the file plays `episodes` episodes, all in one compiled rollout (each
    policy on its own block of the envs). Returns the header, returns [P, E], observations
    [T + 1, P, E, obs], alive [T + 1, P, E] and, with `with_actions` and mean actions, the
    action at each observation [T + 1, P, E, act] (else None)."""
    import jax

    from agpo_jax.play import rollout

    header, count, policy = stacked_policy(path, episodes)
    returns, observations, alive = rollout(header["env"], policy, count * episodes,
                                           jax.random.PRNGKey(seed), sample=sample)
    actions = (np.asarray(jax.jit(jax.vmap(policy))(observations))
               if with_actions and not sample else None)
    per_policy = lambda x: np.asarray(x).reshape((x.shape[0], count, episodes) + x.shape[2:])
    return (header, np.asarray(returns).reshape(count, episodes), per_policy(observations),
            per_policy(alive), None if actions is None else per_policy(actions))


def measure(path: str, episodes: int, sample: bool, seed: int) -> List[Dict]:
    """One row of the measures above per policy of the file."""
    header, returns, observations, alive, _ = play(path, episodes, sample, seed)
    rows = []
    for index, info in enumerate(header["sources"]):
        row = {"file": path, "policy": index + 1, "name": info.get("name", str(index + 1)),
               "return": float(returns[index].mean()),
               **motion(observations[:, index], alive[:, index])}
        row["pattern"] = pattern(row)
        rows.append(row)
    return rows


def labels(paths) -> Dict[str, str]:
    """Short names for the files: each path below the folder they share (the file's name
    alone when there is one file)."""
    paths = list(dict.fromkeys(paths))
    if len(paths) == 1:
        return {paths[0]: os.path.basename(paths[0])}
    shared = os.path.commonpath([os.path.abspath(p) for p in paths])
    return {p: os.path.relpath(os.path.abspath(p), shared) for p in paths}


def table(rows: List[Dict]) -> str:
    lines = ["| file | policy | return | upright | off-centre | passes | longest | speed at top | pattern |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---|"]
    names = labels(r["file"] for r in rows)
    for r in rows:
        lines.append(f"| {names[r['file']]} | {r['policy']} | {r['return']:.1f} | "
                     f"{100 * r['upright']:.1f}% | {100 * r['off_centre']:.1f}% | "
                     f"{r['passes']:.1f} | {r['longest']:.0f} | {r['speed_at_top']:.2f} | "
                     f"{r['pattern']} |")
    return "\n".join(lines)


def summary(rows: List[Dict]) -> str:
    """Per file: how many policies show each pattern."""
    out, names = [], labels(r["file"] for r in rows)
    for path in names:
        mine = [r for r in rows if r["file"] == path]
        counts: Dict[str, int] = {}
        for r in mine:
            counts[r["pattern"]] = counts.get(r["pattern"], 0) + 1
        parts = ", ".join(f"{k} {v}" for k, v in sorted(counts.items()))
        out.append(f"{names[path]}: {len(mine)} policies, return "
                   f"{np.mean([r['return'] for r in mine]):.1f}; {parts}")
    return "\n".join(out)


def add_playback_arguments(parser) -> None:
    """--episodes, --seed and --json, as the cartpole playback scripts take them."""
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", default=None, metavar="FILE", help="write the rows here too")


def parse_playback(parser, argv):
    """parse_args, then one parser error for an episode count below 1."""
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error("--episodes must be at least 1")
    return args


def check_policy_files(parser, paths, task: str, what: str) -> None:
    """One parser error, before anything compiles, for a missing file or one whose policies
    are not of a task whose name starts with `task` (cartpole: either swing-up)."""
    from agpo_jax.demos import policies
    for path in paths:
        if not os.path.exists(path):
            parser.error(f"{path} does not exist")
        try:
            env = policies.read_header(path)["env"]
        except policies.DemoError as error:
            parser.error(str(error))
        if not env.startswith(task):
            parser.error(f"{path} holds {env} policies; this reads {what} only")


def check_cartpole_files(parser, paths, what: str = "cartpole") -> None:
    check_policy_files(parser, paths, "cartpole", what)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("files", nargs="+", help="policy files (.npz)")
    parser.add_argument("--sample", action="store_true", help="drawn actions, as in training")
    add_playback_arguments(parser)
    args = parse_playback(parser, argv)
    check_cartpole_files(parser, args.files, "cartpole motion")
    rows = [row for path in args.files
            for row in measure(path, args.episodes, args.sample, args.seed)]
    print(table(rows))
    print(summary(rows))
    if args.json:
        write_json(args.json, {
            **cpu_provenance("experiments/analysis/motion.py", argv),
            "sample": args.sample, "episodes": args.episodes, "seed": args.seed, "rows": rows})

if __name__ == "__main__":
    main()
