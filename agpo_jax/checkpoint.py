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


class CheckpointError(RuntimeError):
    """No checkpoint of a run could be restored."""


def _manager(directory: str, max_to_keep: int = 2) -> ocp.CheckpointManager:
    options = ocp.CheckpointManagerOptions(max_to_keep=max_to_keep, create=True)
    return ocp.CheckpointManager(os.path.abspath(directory), options=options)


def save(directory: str, step: int, state: Any, extra: dict) -> None:
    """Saves `state` (any pytree) and a JSON-able `extra` dict as checkpoint `step`.

    Zero-size leaves (an MJX state has some) are left out, since orbax refuses to write
    them; restoring rebuilds them from the template, whose shapes fix them."""
    leaves = [np.asarray(x) for x in jax.tree.leaves(state)]
    meta = dict(extra, format_version=FORMAT_VERSION, num_leaves=len(leaves))
    arrays = {f"leaf_{i:05d}": x for i, x in enumerate(leaves) if x.size}
    with _manager(directory) as manager:
        manager.save(step, args=ocp.args.Composite(
            state=ocp.args.StandardSave(arrays), meta=ocp.args.JsonSave(meta)))
        manager.wait_until_finished()


def all_steps(directory: str) -> list:
    """The saved checkpoints' steps, oldest first."""
    if not os.path.isdir(directory):
        return []
    with _manager(directory) as manager:
        return sorted(manager.all_steps())


def latest_step(directory: str) -> Optional[int]:
    steps = all_steps(directory)
    return steps[-1] if steps else None


def _restore_step(directory: str, template: Any, step: int) -> Tuple[Any, dict]:
    with _manager(directory) as manager:
        restored = manager.restore(step, args=ocp.args.Composite(
            state=ocp.args.StandardRestore(), meta=ocp.args.JsonRestore()))
    meta = restored["meta"]
    leaves, treedef = jax.tree.flatten(template)
    if meta.get("num_leaves") != len(leaves):
        raise ValueError(f"checkpoint has {meta.get('num_leaves')} arrays but this config "
                         f"builds a state of {len(leaves)} (another config, or another agpo_jax version)")
    arrays = restored["state"]
    values = []
    for i, leaf in enumerate(leaves):
        shape, dtype = tuple(leaf.shape), np.dtype(leaf.dtype)
        name = f"leaf_{i:05d}"
        value = (np.asarray(arrays[name]).astype(dtype) if name in arrays
                 else np.zeros(shape, dtype))
        if value.shape != shape:
            raise ValueError(f"array {i} has shape {value.shape}, expected {shape}; resume "
                             f"with the same config and seed count")
        values.append(value)
    return jax.tree.unflatten(treedef, values), meta


def restore(directory: str, template: Any, step: Optional[int] = None,
            report=None) -> Tuple[Any, dict]:
    """Restores into the structure of `template` (a state, or its `jax.eval_shape`).

    Without `step`, the latest checkpoint that restores: one that fails (a truncated
    file, say) is reported through `report(message)` and the one before it is tried.
    Raises CheckpointError if none restores."""
    steps = [step] if step is not None else all_steps(directory)[::-1]
    if not steps:
        raise CheckpointError(f"{directory}: no checkpoint to resume from")
    failures = []
    for candidate in steps:
        try:
            restored = _restore_step(directory, template, candidate)
        except Exception as error:  # orbax raises many kinds on a damaged checkpoint
            reason = str(error).strip().splitlines()[0][:200] if str(error).strip() else type(error).__name__
            failures.append(f"checkpoint {candidate}: {reason}")
            if report is not None and candidate != steps[-1]:
                report(f"checkpoint {candidate} in {directory} does not restore ({reason}); "
                       f"trying the one before it")
            continue
        for failed in steps[:steps.index(candidate)]:  # kept aside, so a later save can use N
            os.replace(os.path.join(directory, str(failed)),
                       os.path.join(directory, f"{failed}.damaged"))
        return restored
    raise CheckpointError(f"{directory}: no checkpoint restores ({'; '.join(failures)})")


def load_leaves(directory: str, step: Optional[int] = None) -> list:
    """The saved state's leaves in order, as numpy arrays (zero-size leaves as None)."""
    with _manager(directory) as manager:
        step = manager.latest_step() if step is None else step
        restored = manager.restore(step, args=ocp.args.Composite(
            state=ocp.args.StandardRestore(), meta=ocp.args.JsonRestore()))
    arrays = restored["state"]
    return [np.asarray(arrays[f"leaf_{i:05d}"]) if f"leaf_{i:05d}" in arrays else None
            for i in range(restored["meta"]["num_leaves"])]
