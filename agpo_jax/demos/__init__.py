"""Demonstrations: the dataset format, the shipped pools, and mixtures drawn from them.

    demos = load("my_demos.npz", obs_size, action_size)   # checked, or DemoError
    pool = shipped_pool("maze")                            # all sources
    demos = mix(pool, [5, 5, 5, 5])                        # trajectories per source

A task's default set has the composition of the paper's Table 2: 1/4 of the
trajectories from Source 1 and the rest from Sources 2-4 (`DEFAULT_MIX`).
"""

from __future__ import annotations

import os

from agpo_jax.demos.dataset import (DemoError, Demos, from_trajectories, load, mix, parse_mix,
                                    save, select_trajectories, validate)

DATA_DIR = os.path.join(os.path.dirname(os.path.dirname(__file__)), "data")
DEFAULT_MIX = {"maze": (5, 5, 5, 5)}
# Sparse tasks learn from their dense tasks' demos, as the paper does.
POOL_OF = {"maze": "maze", "halfcheetah_sparse": "halfcheetah", "walker2d_sparse": "walker2d",
           "cartpole_swingup_sparse": "cartpole_swingup"}


def pool_path(env_name: str) -> str:
    return os.path.join(DATA_DIR, f"{POOL_OF.get(env_name, env_name)}_pool.npz")


def shipped_pool(env_name: str, obs_size=None, action_size=None) -> Demos:
    path = pool_path(env_name)
    if not os.path.exists(path):
        raise DemoError(f"{path}: no demonstrations ship for env {env_name!r} yet; pass your own "
                        f"with --demos PATH (see the README's 'Bring your own demos')")
    return load(path, obs_size, action_size)


def resolve_demos(config, obs_size: int, action_size: int) -> Demos:
    """The demo set a config asks for: --demos PATH, else the shipped pool, mixed."""
    if config.demos:
        demos = load(config.demos, obs_size, action_size)
        if config.demo_mix:
            demos = mix(demos, parse_mix(config.demo_mix), seed=config.seed)
        return demos
    pool = shipped_pool(config.env, obs_size, action_size)
    counts = parse_mix(config.demo_mix) if config.demo_mix else DEFAULT_MIX.get(
        POOL_OF.get(config.env, config.env), (5, 5, 5, 5))
    return mix(pool, counts, seed=0)


__all__ = ["DATA_DIR", "DEFAULT_MIX", "DemoError", "Demos", "from_trajectories", "load", "mix",
           "parse_mix", "pool_path", "resolve_demos", "save", "select_trajectories",
           "shipped_pool", "validate"]
