"""Checkpoints of the whole train state with orbax, written atomically.

The state (params, optimiser, normaliser, env, bonus/detector/replay state,
RNG and counters) is saved as its flat list of leaves, together with the
config and the metrics rows so far; restoring unflattens the leaves into the
structure of a freshly built state, so any pytree node type round-trips.
Orbax writes each step to a temporary directory and renames it when complete,
so a killed run never leaves a half-written checkpoint.
"""

from __future__ import annotations

import os
from typing import Any, Optional, Tuple

import jax
import numpy as np
import orbax.checkpoint as ocp

FORMAT_VERSION = 1


def _manager(directory: str, max_to_keep: int = 2) -> ocp.CheckpointManager:
    options = ocp.CheckpointManagerOptions(max_to_keep=max_to_keep, create=True)
    return ocp.CheckpointManager(os.path.abspath(directory), options=options)


def save(directory: str, step: int, state: Any, extra: dict) -> None:
    """Saves `state` (any pytree) and a JSON-able `extra` dict as checkpoint `step`."""
    leaves = [np.asarray(x) for x in jax.tree.leaves(state)]
    meta = dict(extra, format_version=FORMAT_VERSION, num_leaves=len(leaves))
    with _manager(directory) as manager:
        manager.save(step, args=ocp.args.Composite(
            state=ocp.args.StandardSave({f"leaf_{i:05d}": x for i, x in enumerate(leaves)}),
            meta=ocp.args.JsonSave(meta)))
        manager.wait_until_finished()


def latest_step(directory: str) -> Optional[int]:
    if not os.path.isdir(directory):
        return None
    with _manager(directory) as manager:
        return manager.latest_step()


def restore(directory: str, template: Any, step: Optional[int] = None) -> Tuple[Any, dict]:
    """Restores into the structure of `template` (e.g. a freshly initialised state)."""
    with _manager(directory) as manager:
        step = manager.latest_step() if step is None else step
        if step is None:
            raise FileNotFoundError(f"{directory}: no checkpoint to resume from")
        restored = manager.restore(step, args=ocp.args.Composite(
            state=ocp.args.StandardRestore(), meta=ocp.args.JsonRestore()))
    meta = restored["meta"]
    leaves, treedef = jax.tree.flatten(template)
    if meta.get("num_leaves") != len(leaves):
        raise ValueError(f"{directory}: checkpoint has {meta.get('num_leaves')} arrays but this "
                         f"config builds a state of {len(leaves)}; resume with the same config")
    arrays = restored["state"]
    values = [np.asarray(arrays[f"leaf_{i:05d}"]).astype(np.asarray(leaf).dtype)
              for i, leaf in enumerate(leaves)]
    for i, (value, leaf) in enumerate(zip(values, leaves)):
        if value.shape != np.shape(leaf):
            raise ValueError(f"{directory}: array {i} has shape {value.shape}, expected "
                             f"{np.shape(leaf)}; resume with the same config and seed count")
    return jax.tree.unflatten(treedef, values), meta

