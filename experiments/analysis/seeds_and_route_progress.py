"""Trains METHODS (comma-separated) on the maze preset, SEEDS vmapped seeds, then rolls out
each final policy's deterministic actions from the start (300 steps) and prints, per seed,
the last eval's task return and the route progress: the furthest point along Source 1's
waypoint route (agpo_jax.envs.maze.ROUTES) that the rollout comes closest to.
Run from the repository root: python experiments/analysis/seeds_and_route_progress.py agpo,pofd,ppo 5
(FIELD=VALUE arguments after SEEDS override preset fields; none were given for experiments/results/maze_bonus/seeds_and_route_progress.txt.)
"""
import json, sys, time
import jax, jax.numpy as jnp, numpy as np
from agpo_jax.config import TrainConfig
from agpo_jax.methods import build
from agpo_jax.presets import preset
from agpo_jax.envs.maze import ROUTES, Maze

SEEDS = int(sys.argv[2]) if len(sys.argv) > 2 else 5
route = np.array(ROUTES["u_maze"], np.float32)
seg = route[1:] - route[:-1]; seglen = np.linalg.norm(seg, axis=1); cum = np.concatenate([[0], np.cumsum(seglen)])

def progress(pos):  # pos [T,2] -> cumulative route length at the closest route point, per t
    p = pos[:, None, :] - route[None, :-1]
    t = np.clip((p * seg).sum(-1) / seglen**2, 0, 1)
    closest = route[None, :-1] + t[..., None] * seg
    d = np.linalg.norm(pos[:, None] - closest, axis=-1)
    k = d.argmin(1)
    return cum[k] + t[np.arange(len(pos)), k] * seglen[k]

for method in sys.argv[1].split(","):
    extra = dict(kv.split("=") for kv in sys.argv[3:])
    cfg = {**preset("maze"), "env": "maze", "method": method}
    for k, v in extra.items():
        cfg[k] = type(cfg.get(k, 0.0))(float(v)) if k in cfg else float(v)
    config = TrainConfig(**cfg)
    tr = build(config)
    keys = jax.random.split(jax.random.PRNGKey(config.seed), SEEDS)
    t0 = time.time()
    state, metrics = jax.jit(jax.vmap(tr.train, in_axes=(0, None)))(keys, config.hparams())
    ret = np.asarray(metrics["eval/task_return"])
    env = Maze()
    act = tr.policy
    def roll(params, stats, key):
        pol = act(params, stats)
        def f(s, _):
            s2 = env.step(s, pol(s.obs))
            s2 = jax.tree.map(lambda a, b: jnp.where(s.done > 0, a, b), s, s2)
            return s2, s2.physics
        _, ps = jax.lax.scan(f, env.reset(key), None, length=300)
        return ps
    ps = np.asarray(jax.vmap(roll)(state.params["policy"], state.obs_stats, keys))
    prog = np.array([progress(p).max() for p in ps])
    print(json.dumps(dict(method=method, extra=extra, s=round(time.time() - t0, 1),
                          final=ret[:, -1].round(2).tolist(), curve_mean=ret.mean(1).round(2).tolist(),
                          progress=prog.round(1).tolist(), route_len=float(cum[-1]),
                          endpos=ps[:, -1].round(1).tolist())), flush=True)
