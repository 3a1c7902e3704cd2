"""Demonstrations: the dataset format, the shipped pools, and mixtures drawn from them.

    demos = load("my_demos.npz", obs_size, action_size)   # checked, or DemoError
    pool = shipped_pool("maze")                            # all sources
    demos = mix(pool, [5, 5, 5, 5])                        # trajectories per source

A task's default set has the composition of the paper's Table 2: 1/4 of the
trajectories from Source 1 and the rest from Sources 2-4 (`DEFAULT_MIX`).
"""

from __future__ import annotations

import os
from typing import Callable, Optional

from agpo_jax.demos.dataset import (DemoError, Demos, from_trajectories, load, mix, save,
                                    select_trajectories, validate)

DATA_DIR = os.path.join(os.path.dirname(os.path.dirname(__file__)), "data")
# The paper's Table 2: trajectories per source in each task's default demo set. Most rows
# are 5 per source (1/4 from Source 1); Hopper and Walker2d list their own counts.
DEFAULT_MIX = {"maze": (5, 5, 5, 5), "halfcheetah": (5, 5, 5, 5), "hopper": (4, 6, 8, 10),
               "reacher": (5, 5, 5, 5), "swimmer": (5, 5, 5, 5), "walker2d": (5, 7, 6, 10),
               "cartpole_swingup": (5, 5, 5, 5), "cartpole_swingup_sparse": (5, 5, 5, 5),
               "finger_spin": (5, 5, 5, 5)}
# The paper's Table 3 (Demo 1-5): 20 trajectories each, so the same number of state-action
# pairs on tasks of fixed episode length, with Source 1's share rising from 1/4 to all.
# The counts are ours (the paper gives only each set's mean return); one rule for both tasks.
TABLE3 = {"demo1": (5, 5, 5, 5), "demo2": (7, 5, 4, 4), "demo3": (10, 4, 3, 3),
          "demo4": (12, 4, 2, 2), "demo5": (20, 0, 0, 0)}
# Trajectories per source that make_demos.py writes into a pool: enough for Table 2 and 3.
POOL_COUNTS = (20, 10, 10, 10)
# Sparse tasks learn from their dense tasks' demos, as the paper does, unless a pool of their
# own is shipped (Table 1 lists Cartpole.Swingup_Sparse's sources by the sparse return).
POOL_OF = {"maze": "maze", "halfcheetah_sparse": "halfcheetah", "walker2d_sparse": "walker2d",
           "cartpole_swingup_sparse": "cartpole_swingup"}


def pool_name(env_name: str, shipped: Optional[Callable[[str], bool]] = None) -> str:
    """The task whose pool `env_name` learns from: its own where `shipped(name)` (default:
    the file is in agpo_jax/data/), else its dense task's for a sparse task."""
    shipped = shipped or (lambda name: os.path.exists(os.path.join(DATA_DIR, f"{name}_pool.npz")))
    return env_name if shipped(env_name) else POOL_OF.get(env_name, env_name)


def pool_path(env_name: str) -> str:
    return os.path.join(DATA_DIR, f"{pool_name(env_name)}_pool.npz")


def sources_path(env_name: str) -> str:
    """The file of the source policies behind a shipped pool (see demos/policies.py)."""
    return os.path.join(DATA_DIR, f"{pool_name(env_name)}_sources.npz")


def parse_mix(text: str) -> list[int]:
    """'5,5,5,5' (trajectories per source) or a Table 3 preset name, 'demo1' .. 'demo5'."""
    name = text.strip().lower()
    if name in TABLE3:
        return list(TABLE3[name])
    try:
        counts = [int(c) for c in text.split(",")]
    except ValueError:
        counts = []
    if not counts or any(c < 0 for c in counts) or sum(counts) == 0:
        raise DemoError(f"demo mix {text!r} is neither trajectory counts per source (e.g. 5,5,5,5) "
                        f"nor one of the Table 3 presets {', '.join(TABLE3)}")
    return counts


def shipped_pool(env_name: str, obs_size=None, action_size=None) -> Demos:
    path = pool_path(env_name)
    if not os.path.exists(path):
        raise DemoError(f"{path}: no demonstrations ship for env {env_name!r} yet; pass your own "
                        f"with --demos PATH (see the README's 'Bring your own demos')")
    return load(path, obs_size, action_size)


def shipped_set(env_name: str, demo_mix: str = "", obs_size=None, action_size=None) -> Demos:
    """The set drawn from the shipped pool: `demo_mix` ('5,5,5,5' or 'demo1'..'demo5'), else
    the task's default (Table 2), always with seed 0 so that every run sees the same set."""
    pool = shipped_pool(env_name, obs_size, action_size)
    counts = parse_mix(demo_mix) if demo_mix else default_mix(env_name)
    return mix(pool, counts, seed=0)


def default_mix(env_name: str) -> tuple:
    """Trajectories per source in the task's default demo set (5 per source if unlisted)."""
    return tuple(DEFAULT_MIX.get(pool_name(env_name), (5, 5, 5, 5)))


def demo_file(config) -> str:
    """The file a config's demos come from: --demos PATH, else the task's shipped pool."""
    return config.demo.demos or pool_path(config.env)


def file_sha256(path: str) -> str:
    """The file's content hash: what a result records of the demos it learned from, so that
    results of different pools are never mixed."""
    import hashlib

    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def resolve_demos(config, obs_size: int, action_size: int) -> Demos:
    """The demo set a config asks for: --demos PATH, else the shipped pool, mixed."""
    if config.demo.demos:
        demos = load(config.demo.demos, obs_size, action_size)
        if config.demo.demo_mix:
            demos = mix(demos, parse_mix(config.demo.demo_mix), seed=config.seed)
        return demos
    return shipped_set(config.env, config.demo.demo_mix, obs_size, action_size)


__all__ = ["DATA_DIR", "DEFAULT_MIX", "POOL_COUNTS", "TABLE3", "DemoError", "Demos",
           "default_mix", "demo_file", "file_sha256", "from_trajectories", "load", "mix",
           "parse_mix", "pool_name",
           "pool_path", "resolve_demos", "save", "select_trajectories", "shipped_pool",
           "shipped_set", "sources_path", "validate"]
