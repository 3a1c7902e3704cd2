"""Where a run's own final bonus pays on sparse cartpole: A_q, 1 - A_d and B by region.

    python experiments/analysis/final_bonus.py AGPO_RECORD.json [--episodes 10] [--json OUT]

AGPO_RECORD is an AGPO cell's fig5 record that kept its final detectors (its `detectors`
file, `<cell>_detectors.npz`). Program k's final policy plays `--episodes` episodes with
its mean action (motion.py), and each live step (s, a, s') is scored with program k's own
final A_d and A_q: B = A_q(s') (1 - A_d(s, a)) as the run left its detectors. A_q depends
on what the run visited, so only its own file can say this; demo_likeness.py refits A_d
alone. Each step is put in one region by where s' lies:

- rewarded: the pole within cos θ > 0.995 of upright and the cart within 0.25 of the
  centre, where the sparse task pays 1;
- upright off the centre: the pole in that band, the cart outside the centre's;
- below: the pole outside the band.

Per program, and over all programs' steps pooled: each region's share of the live steps
and the mean A_q, 1 - A_d and B on it (empty regions are left blank).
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
from demo_likeness import read_agpo_cartpole_record  # noqa: E402
from motion import (CART_BAND, COS, COS_BAND, X, add_playback_arguments,  # noqa: E402
                    parse_playback, play)

REGIONS = ("rewarded", "upright off the centre", "below")
FACTORS = ("A_q", "1 - A_d", "B")


def region_of(observations: np.ndarray) -> np.ndarray:
    """Each cartpole observation's region [...] as an index into REGIONS."""
    upright = observations[..., COS] > COS_BAND
    centred = np.abs(observations[..., X]) < CART_BAND
    return np.where(upright & centred, 0, np.where(upright, 1, 2))


def by_region(factors: Dict[str, np.ndarray], region: np.ndarray, live: np.ndarray) -> Dict:
    """{region: {share, A_q, 1 - A_d, B}} over the live steps (same-shaped arrays)."""
    out = {}
    for index, name in enumerate(REGIONS):
        mask = live & (region == index)
        means = {f: float(factors[f][mask].mean()) if mask.any() else float("nan")
                 for f in FACTORS}
        out[name] = dict(share=float(mask.sum() / max(live.sum(), 1)), **means)
    return out


def record_scorer(record_path: str):
    """(record, config, env, demo pairs, jitted factor scores) of an AGPO cell's record: what
    scores (s, a, s') under detectors saved from its run (`load_programs`)."""
    import jax

    from agpo_jax import envs
    from agpo_jax.bonuses import agpo
    from agpo_jax.demos import resolve_demos
    from agpo_jax.resolve import resolve

    with open(record_path) as f:
        record = json.load(f)
    config = resolve(record["config"])
    env = envs.make(config.env)
    demos = resolve_demos(config, env.observation_size, env.action_size)
    pairs = np.concatenate([demos.obs, demos.action], axis=1)
    scores = jax.jit(agpo.make_factor_scores(config, pairs, env.observation_size))
    return record, config, env, pairs, scores


def load_programs(path: str, record, config, env, pairs) -> list:
    """[programs] the detectors in a file that fig5 saved for the record's cell."""
    import jax

    from agpo_jax.bonuses import agpo

    state = agpo.load_detectors(path, config, pairs, env.observation_size)
    return [jax.tree.map(lambda x, k=k: x[k], state) for k in range(len(record["task_return"][-1]))]


def load(record_path: str):
    """(record, config, factor_scores, [programs] detectors) of an AGPO cell's record."""
    record, config, env, pairs, scores = record_scorer(record_path)
    path = os.path.join(os.path.dirname(record_path), record["detectors"])
    return record, config, scores, load_programs(path, record, config, env, pairs)


def measure(record_path: str, episodes: int, seed: int) -> Dict:
    """Every program's policy against its own detectors; rows per program and pooled."""
    record, config, scores, programs = load(record_path)
    policies = os.path.join(os.path.dirname(record_path), record["policies"])
    _, returns, observations, alive, actions = play(policies, episodes, False, seed,
                                                    with_actions=True)
    # step t takes obs[t] to obs[t + 1]; it is live when alive[t + 1]
    obs, next_obs, live = observations[:-1], observations[1:], alive[1:] > 0
    region = region_of(next_obs)
    factors = {f: np.zeros(live.shape) for f in FACTORS}
    for k, state in enumerate(programs):
        flat = lambda x: x[:, k].reshape((-1, x.shape[-1]))
        quality, demo_like = (np.asarray(v).reshape(live[:, k].shape) for v in scores(
            state, flat(obs), flat(actions[:-1]), flat(next_obs)))
        factors["A_q"][:, k], factors["1 - A_d"][:, k] = quality, demo_like
        factors["B"][:, k] = quality * demo_like
    rows = [dict(program=k + 1, seed=k % record["seeds"], **{"return": float(returns[k].mean())},
                 regions=by_region({f: v[:, k] for f, v in factors.items()}, region[:, k], live[:, k]))
            for k in range(len(programs))]
    return dict(programs=rows, pooled=by_region(factors, region, live),
                detector=config.agpo.detector)


def table(result: Dict) -> str:
    head = " | ".join(f"{f} {r}" for r in ("rewarded", "off-centre", "below") for f in FACTORS)
    lines = [f"| program | return | steps rewarded / off-centre / below | {head} |",
             "|---|---:|---:|" + "---:|" * (3 * len(FACTORS))]
    rows = result["programs"] + [dict(program="all", regions=result["pooled"])]
    for row in rows:
        regions = [row["regions"][name] for name in REGIONS]
        shares = " / ".join(f"{100 * r['share']:.0f}%" for r in regions)
        cells = " | ".join("" if np.isnan(r[f]) else f"{r[f]:.3f}" for r in regions for f in FACTORS)
        ret = "" if "return" not in row else f"{row['return']:.1f}"
        lines.append(f"| {row['program']} | {ret} | {shares} | {cells} |")
    return "\n".join(lines)


def main(argv=None) -> Dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("record", help="an AGPO cell's fig5 record (.json) on a cartpole task")
    add_playback_arguments(parser)
    args = parse_playback(parser, argv)
    record = read_agpo_cartpole_record(parser, args.record)
    if not record.get("detectors"):
        parser.error(f"{args.record} kept no final detectors (fig5 writes them as "
                     f"<cell>_detectors.npz); run the cell again to keep them")
    result = measure(args.record, args.episodes, args.seed)
    print(table(result))
    if args.json:
        write_json(args.json, {**cpu_provenance("experiments/analysis/final_bonus.py", argv),
                               "record": args.record, "episodes": args.episodes,
                               "seed": args.seed, **result})
    return result


if __name__ == "__main__":
    main()
