"""Data-parallel training over the local devices with jax.sharding (GSPMD).

Two layouts of the same program, chosen by where the train state is placed:

  "env":   every env-batch array (the env states and each env's running return)
           is split along its env axis over a 1-D `Mesh` named "data"; the rest
           (params, optimiser, normaliser, bonus state) is replicated. `jit`
           partitions the program from these input shardings: each device steps
           its share of the envs, and the loss, a mean over the global batch,
           gives gradients averaged across devices.
  "seeds": a vmapped seed sweep puts its seed axis on the mesh instead, so each
           device runs whole seeds.

With one device both are the plain program. Checkpoints hold host arrays, so a
run saved on N devices restores on M (the state is re-placed after loading).
"""

from __future__ import annotations

from typing import Any

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

AXIS = "data"
LAYOUTS = ("env", "seeds")


def check_layout(n_devices: int, layout: str, num_envs: int, seeds: int) -> None:
    """Raises ValueError naming the fix when the batch does not divide over the devices."""
    available = len(jax.devices())
    if n_devices < 1 or n_devices > available:
        raise ValueError(f"--devices {n_devices}: this host has {available} device(s); "
                         f"use 1..{available}.")
    if layout not in LAYOUTS:
        raise ValueError(f"--shard {layout!r}: choose one of {', '.join(LAYOUTS)}.")
    if layout == "env" and num_envs % n_devices:
        raise ValueError(f"num_envs = {num_envs} does not divide over {n_devices} devices; "
                         f"set --num-envs to a multiple of {n_devices} (and batch_size * "
                         f"num_minibatches to a multiple of that).")
    if layout == "seeds" and seeds % n_devices:
        raise ValueError(f"--seeds {seeds} does not divide over {n_devices} devices; "
                         f"use a multiple of {n_devices} seeds, or --shard env.")


def make_mesh(n_devices: int) -> Mesh:
    return Mesh(np.array(jax.devices()[:n_devices]), (AXIS,))


def place_state(state: Any, mesh: Mesh, layout: str, seed_axis: bool = True) -> Any:
    """Puts a (seed-vmapped) TrainState on `mesh` in the given layout.

    Args:
        state: a TrainState; with `seed_axis`, every leaf has a leading [S] axis.
        layout: "env" splits env-batch arrays on their env axis; "seeds" splits axis 0.
    """
    replicated = NamedSharding(mesh, PartitionSpec())
    if layout == "seeds":
        split = NamedSharding(mesh, PartitionSpec(AXIS))
        return jax.tree.map(lambda x: jax.device_put(x, split if np.ndim(x) else replicated), state)
    env_axis = 1 if seed_axis else 0
    spec = PartitionSpec(*([None] * env_axis + [AXIS]))
    by_env = NamedSharding(mesh, spec)
    put_env = lambda x: jax.device_put(x, by_env if np.ndim(x) > env_axis else replicated)
    put_rep = lambda x: jax.device_put(x, replicated)
    return state.replace(
        params=jax.tree.map(put_rep, state.params),
        opt_state=jax.tree.map(put_rep, state.opt_state),
        obs_stats=jax.tree.map(put_rep, state.obs_stats),
        env_state=jax.tree.map(put_env, state.env_state),
        bonus_state=jax.tree.map(put_rep, state.bonus_state),
        key=put_rep(state.key), update_step=put_rep(state.update_step),
        env_steps=put_rep(state.env_steps), episode_return=put_env(state.episode_return),
        episode_rewarded=put_env(state.episode_rewarded))


def replicate(tree: Any, mesh: Mesh) -> Any:
    sharding = NamedSharding(mesh, PartitionSpec())
    return jax.tree.map(lambda x: jax.device_put(x, sharding), tree)
