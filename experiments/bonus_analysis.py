"""Does the anomaly score see demonstration quality? The paper's Fig. 3 and Fig. 4 / Q1.

fig3 (the maze, CPU): trajectories of four known qualities (the scripted sources, fresh
    episodes); an isolation forest fitted on all their states scores each state; we
    report the rank correlation of trajectory return with the trajectory's mean score
    and draw the map, the trajectories by return and the states by score.

fig4 (a task with shipped source policies, e.g. halfcheetah; the maze works too):
    A_d is fitted on the task's default demo set (Table 2's mix); A_q on the next-states
    of 20 trajectories from the four sources (5 each); then 20 fresh trajectories (5 per
    source) are scored. We report the rank correlation of trajectory return with the
    mean of 1 - A_d(s, a) and with the mean of B = A_q(s') (1 - A_d(s, a)), and draw the
    evaluation pairs' PCA coloured by return, by 1 - A_d and by B. The detectors and the
    score calibration are the trainer's own (agpo_jax/bonuses/agpo.py, the task's preset).

    python experiments/bonus_analysis.py fig3 --out experiments/results/fig3_maze
    python experiments/bonus_analysis.py fig4 --task halfcheetah --out experiments/results/fig4_halfcheetah
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from provenance import device_kind, run_header


def save_scatter_png(fig, path: str, dpi: int = 110) -> None:
    """Writes a scatter figure as a 256-colour PNG: tens of thousands of points in a
    continuous colour map make a full-colour PNG three times the size, for a figure that
    reads the same (the figures are committed beside their records)."""
    import io

    from PIL import Image

    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi)
    buffer.seek(0)
    image = Image.open(buffer).convert("RGB")
    image.quantize(colors=256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE).save(
        path, optimize=True)


def provenance(argv):
    return run_header("experiments/bonus_analysis.py", argv)


def rank(x: np.ndarray) -> np.ndarray:
    """Ranks with ties averaged (as scipy.stats.rankdata)."""
    x = np.asarray(x, np.float64)
    order = np.argsort(x, kind="stable")
    ranks = np.empty(len(x))
    ranks[order] = np.arange(len(x))
    for value in np.unique(x):
        tied = x == value
        ranks[tied] = ranks[tied].mean()
    return ranks


def spearman(a, b) -> float:
    ra, rb = rank(a), rank(b)
    ra, rb = ra - ra.mean(), rb - rb.mean()
    denominator = np.sqrt((ra**2).sum() * (rb**2).sum())
    return float((ra * rb).sum() / denominator) if denominator > 0 else float("nan")


def maze_sampler(per_source: int):
    """seed -> fresh episodes of the four scripted maze sources:
    (obs, actions, next_obs, returns, source), per-episode lists then [n] arrays."""
    from agpo_jax.demos import maze as maze_demos

    def sample(seed):
        pool = maze_demos.make_pool(per_source=per_source, seed=seed)
        obs, actions, next_obs = [], [], []
        for t in range(pool.num_trajectories):
            rows = pool.trajectory == t
            o = pool.obs[rows]
            obs.append(o)
            actions.append(pool.action[rows])
            next_obs.append(np.concatenate([o[1:], o[-1:]]))  # the last next-state: held
        return obs, actions, next_obs, pool.returns.astype(np.float64), pool.trajectory_sources()

    return sample


def policy_sampler(task: str, per_source: int):
    """seed -> fresh deterministic episodes of the task's four shipped source policies.

    The env, the policies and the compiled rollout are made once, for every call."""
    import jax

    from agpo_jax import demos as demo_lib
    from agpo_jax import envs
    from agpo_jax.demos import collect, policies

    env = envs.make(task)
    path = demo_lib.sources_path(task)
    header = policies.read_header(path)
    loaded = [policies.load_policy(path, k) for k in range(len(header["sources"]))]
    run = collect.make_collector(env, policies.policy_act(header), per_source, env.episode_length)

    def sample(seed):
        out = ([], [], [], [], [])
        for k, policy in enumerate(loaded):
            traj = collect.split_episodes(*run((policy.params, policy.obs_stats),
                                               jax.random.PRNGKey(seed * 100 + k)))
            out[0].extend(traj.obs)
            out[1].extend(traj.actions)
            out[2].extend(traj.next_obs)
            out[3].extend(traj.returns.tolist())
            out[4].extend([k] * per_source)
        return out[0], out[1], out[2], np.asarray(out[3]), np.asarray(out[4])

    return sample


def trajectory_sampler(task, per_source):
    return maze_sampler(per_source) if task == "maze" else policy_sampler(task, per_source)


def fig3(args):
    import jax
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from agpo_jax import detectors
    from agpo_jax.envs.maze import GOALS, LAYOUTS, SIZE

    obs, _, _, returns, sources = maze_sampler(args.per_source)(args.seed)
    states = np.concatenate(obs)
    detector = detectors.make("iforest", n_trees=args.trees, sample_size=256)
    params = jax.jit(detector.fit)(jax.random.PRNGKey(args.seed), states)
    scores = np.asarray(jax.jit(detector.score)(params, states))
    lengths = np.array([len(o) for o in obs])
    per_traj = np.array([s.mean() for s in np.split(scores, np.cumsum(lengths)[:-1])])
    rho = spearman(returns, per_traj)

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.8))
    for ax in axes:
        for x0, y0, x1, y1 in LAYOUTS["u_maze"]:
            ax.add_patch(plt.Rectangle((x0, y0), x1 - x0, y1 - y0, color="0.25"))
        ax.add_patch(plt.Circle(GOALS["u_maze"], 6.0, color="gold", alpha=0.6))
        ax.set_xlim(0, SIZE), ax.set_ylim(0, SIZE), ax.set_aspect("equal")
    axes[0].set_title("(a) the maze: entrance lower left, goal (gold)")
    axes[0].plot(8, 8, "g^", ms=12)
    norm = plt.Normalize(returns.min(), returns.max())
    for o, r in zip(obs, returns):
        axes[1].plot(o[:, 0] * SIZE, o[:, 1] * SIZE, color=plt.cm.viridis(norm(r)), lw=0.8)
    fig.colorbar(plt.cm.ScalarMappable(norm, "viridis"), ax=axes[1], label="trajectory return")
    axes[1].set_title("(b) trajectories by return (lighter: better)")
    points = axes[2].scatter(states[:, 0] * SIZE, states[:, 1] * SIZE, c=scores, s=2, cmap="viridis")
    fig.colorbar(points, ax=axes[2], label="isolation-forest score")
    axes[2].set_title(f"(c) states by score (rank corr. with return {rho:.2f})")
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    save_scatter_png(fig, args.out + ".png")
    by_source = {f"Source {k + 1}": dict(mean_return=float(returns[sources == k].mean()),
                                         mean_score=float(per_traj[sources == k].mean()))
                 for k in range(int(sources.max()) + 1)}
    record = dict(figure="fig3", task="maze", trajectories=len(obs), trees=args.trees,
                  seed=args.seed, spearman_return_vs_mean_score=rho, by_source=by_source,
                  device=device_kind(), **provenance(args.argv))
    with open(args.out + ".json", "w") as f:
        json.dump(record, f, indent=2)
    print(json.dumps(record, indent=2))
    return record


def fig4(args):
    import jax
    import jax.numpy as jnp
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from agpo_jax import demos as demo_lib
    from agpo_jax.bonuses.agpo import fit_standardized, make_detector, score_standardized
    from agpo_jax.config import TrainConfig
    from agpo_jax.presets import preset

    t0 = time.time()
    config = TrainConfig(**dict(preset(args.task), env=args.task, method="agpo",
                                detector=args.detector))
    detector = make_detector(config)
    sample = trajectory_sampler(args.task, args.per_source)
    # A_q: the next-states of 20 trajectories from various policies (5 per source).
    q_obs, q_actions, q_next, _, _ = sample(args.seed + 1)
    # 20 fresh trajectories of known quality.
    obs, actions, next_obs, returns, sources = sample(args.seed + 2)
    demos = demo_lib.resolve_demos(config, q_obs[0].shape[-1], q_actions[0].shape[-1])
    key_d, key_q = jax.random.split(jax.random.PRNGKey(args.seed))
    a_d = fit_standardized(detector, key_d, jnp.asarray(demos.pairs()),
                           calibrate=config.agpo.calibrate_scores)
    a_q = fit_standardized(detector, key_q, jnp.asarray(np.concatenate(q_next)),
                           calibrate=config.agpo.calibrate_scores)
    pairs = np.concatenate([np.concatenate(obs), np.concatenate(actions)], axis=-1)
    score = jax.jit(lambda fitted, x: score_standardized(detector, fitted, x))
    density = 1.0 - np.asarray(score(a_d, jnp.asarray(pairs)))            # 1 - A_d(s, a)
    bonus = np.asarray(score(a_q, jnp.asarray(np.concatenate(next_obs)))) * density  # B
    lengths = np.array([len(o) for o in obs])
    cuts = np.cumsum(lengths)[:-1]
    mean_density = np.array([x.mean() for x in np.split(density, cuts)])
    mean_bonus = np.array([x.mean() for x in np.split(bonus, cuts)])
    rho_density, rho_bonus = spearman(returns, mean_density), spearman(returns, mean_bonus)

    z = pairs - pairs.mean(0)
    z = z / np.where(z.std(0) > 1e-6, z.std(0), 1.0)
    _, _, vt = np.linalg.svd(z[:: max(1, len(z) // 20000)], full_matrices=False)
    pc = z @ vt[:2].T
    step_return = np.repeat(returns, lengths)
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.6))
    for ax, values, title in ((axes[0], step_return, "(a) evaluation pairs by trajectory return"),
                              (axes[1], density, f"(b) 1 - A_d  (rank corr. {rho_density:.2f})"),
                              (axes[2], bonus, f"(c) B = A_q (1 - A_d)  (rank corr. {rho_bonus:.2f})")):
        points = ax.scatter(pc[:, 0], pc[:, 1], c=values, s=1, cmap="viridis_r")
        fig.colorbar(points, ax=ax)
        ax.set_title(title), ax.set_xlabel("PC 1"), ax.set_ylabel("PC 2")
    fig.suptitle(f"{args.task}: does the bonus see quality? (PCA of (s, a), darker = higher)")
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    save_scatter_png(fig, args.out + ".png")
    by_source = {f"Source {k + 1}": dict(mean_return=float(returns[sources == k].mean()),
                                         mean_density=float(mean_density[sources == k].mean()),
                                         mean_bonus=float(mean_bonus[sources == k].mean()))
                 for k in range(int(sources.max()) + 1)}
    record = dict(figure="fig4", task=args.task, detector=args.detector,
                  demo_mix=list(demos.source_counts().tolist()), demo_pairs=demos.num_pairs,
                  eval_trajectories=len(obs), seed=args.seed,
                  spearman_return_vs_mean_1_minus_Ad=rho_density,
                  spearman_return_vs_mean_bonus=rho_bonus, by_source=by_source,
                  wall_s=time.time() - t0, device=device_kind(),
                  **provenance(args.argv))
    with open(args.out + ".json", "w") as f:
        json.dump(record, f, indent=2)
    print(json.dumps(record, indent=2))
    return record


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("figure", choices=("fig3", "fig4"))
    parser.add_argument("--task", default="maze")
    parser.add_argument("--detector", default="iforest", choices=("iforest", "ocsvm"))
    parser.add_argument("--per-source", type=int, default=None,
                        help="trajectories per source (fig3: 10, fig4: 5)")
    parser.add_argument("--trees", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", required=True, help="path without extension (.png, .json)")
    args = parser.parse_args(argv)
    args.argv = argv
    if args.per_source is None:
        args.per_source = 10 if args.figure == "fig3" else 5
    return fig3(args) if args.figure == "fig3" else fig4(args)


if __name__ == "__main__":
    main()
