"""Carrying a long run from one device call to the next.

A device call lasts at most 10 minutes and brings back at most 8 files of 16 MiB each,
and what travels to the device is at most 64 MiB. A run that is too long for one call
saves its progress after every eval, and the next call resumes from it.

What is saved is the whole train state except the env states. MJX keeps hundreds of
megabytes of physics data for 10k envs, far too much to carry, so they are left out.
The resumed run resets its envs (and their running episode returns). For PPO that is
one more episode boundary. So a run split over calls is a valid run, though it is not
bit-equal to an unsplit one (`agpo_jax.train --resume`, on one machine, is). Everything
else is kept: params, optimiser, normaliser, the bonus's state (detectors, replay,
discriminator), RNG and counters.

The progress is a folder: `index.json` (the caller's metadata and where each array
lies) and `partNN.npz` files of at most PART_BYTES each. It is written to a temporary
folder and swapped in, so a call killed while saving leaves the last complete one.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from typing import Any, Dict, Optional, Tuple

import numpy as np

SKIPPED = ("env_state", "episode_return")  # reset on resume
PART_BYTES = 15 * 2**20  # under the device's 16 MiB per returned file
COMPACT_OVER = 2**20  # elements; see save(compact=True)
INDEX = "index.json"


def out_of_time(t_start: float, last_chunk_s: float, time_budget: Optional[float]) -> bool:
    """Whether one more chunk like the last one (with a 50% margin) would overrun the
    call's `time_budget` seconds since `t_start`. Never before the first chunk."""
    return bool(time_budget and last_chunk_s
                and time.time() - t_start + 1.5 * last_chunk_s > time_budget)


def exists(folder: Optional[str]) -> bool:
    return bool(folder) and os.path.exists(os.path.join(folder, INDEX))


def read_meta(folder: str) -> dict:
    with open(os.path.join(folder, INDEX)) as f:
        return json.load(f)["meta"]


def _carried(state) -> Dict[str, Any]:
    return {name: getattr(state, name) for name in state.__dataclass_fields__
            if name not in SKIPPED}


def save(folder: str, state, meta: dict, extras: Optional[Dict[str, Any]] = None,
         compact: bool = False) -> None:
    """Saves `state` (a TrainState, possibly vmapped) without its env states, the JSON-able
    `meta`, and `extras` (name -> pytree, e.g. policy snapshots).

    With `compact`, the bonus state's large float32 arrays (AGPO's replay of next-states:
    22 MB for 5 halfcheetah seeds) are stored as float16 and come back rounded to about 3
    significant digits; they only feed the next refit of A_q. Everything else is exact."""
    import jax

    trees = {"state": _carried(state), **(extras or {})}
    tmp = folder.rstrip("/") + ".tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    os.makedirs(tmp)
    layout, part, part_bytes, count = {}, {}, 0, 0

    def flush():
        nonlocal part, part_bytes, count
        if part:
            np.savez(os.path.join(tmp, f"part{count:02d}.npz"), **part)
            count += 1
        part, part_bytes = {}, 0

    def stored(name, key_path, array):
        if (compact and name == "state" and key_path and getattr(key_path[0], "key", None)
                == "bonus_state" and array.dtype == np.float32 and array.size > COMPACT_OVER):
            return array.astype(np.float16)
        return array

    for name, tree in trees.items():
        entries = []
        for i, (key_path, leaf) in enumerate(jax.tree_util.tree_flatten_with_path(tree)[0]):
            array = np.asarray(leaf)
            flat = stored(name, key_path, array).reshape(-1)
            pieces = max(1, -(-flat.nbytes // PART_BYTES))
            keys = []
            for p, piece in enumerate(np.array_split(flat, pieces)):
                if part_bytes and part_bytes + piece.nbytes > PART_BYTES:
                    flush()
                key = f"{name}_{i}_{p}"
                part[key] = piece
                part_bytes += piece.nbytes
                keys.append([count, key])
            entries.append(dict(shape=list(array.shape), dtype=str(array.dtype), pieces=keys))
        layout[name] = entries
    flush()
    with open(os.path.join(tmp, INDEX), "w") as f:
        json.dump(dict(meta=meta, layout=layout, parts=count), f)
    old = folder.rstrip("/") + ".old"
    shutil.rmtree(old, ignore_errors=True)
    if os.path.exists(folder):
        os.replace(folder, old)
    os.replace(tmp, folder)
    shutil.rmtree(old, ignore_errors=True)


def load(folder: str, state, extras: Optional[Dict[str, Any]] = None) -> Tuple[Any, Dict[str, Any], dict]:
    """Restores into the structure of a freshly built `state` (whose env states are kept)
    and of the `extras` templates. Returns (state, extras, meta)."""
    import jax

    with open(os.path.join(folder, INDEX)) as f:
        index = json.load(f)
    parts = [np.load(os.path.join(folder, f"part{k:02d}.npz")) for k in range(index["parts"])]
    try:
        templates = {"state": _carried(state), **(extras or {})}
        restored = {}
        for name, template in templates.items():
            leaves, treedef = jax.tree.flatten(template)
            entries = index["layout"].get(name, [])
            if len(entries) != len(leaves):
                raise ValueError(f"{folder}: the saved {name} has {len(entries)} arrays but this "
                                 f"config builds {len(leaves)}; resume with the same settings")
            values = []
            for i, (entry, leaf) in enumerate(zip(entries, leaves)):
                if tuple(entry["shape"]) != np.shape(leaf):
                    raise ValueError(f"{folder}: {name} array {i} has shape {tuple(entry['shape'])},"
                                     f" expected {np.shape(leaf)}; resume with the same settings "
                                     f"and seed count")
                flat = np.concatenate([parts[k][key] for k, key in entry["pieces"]])
                values.append(jax.numpy.asarray(flat.reshape(entry["shape"]).astype(entry["dtype"])))
            restored[name] = jax.tree.unflatten(treedef, values)
    finally:
        for p in parts:
            p.close()
    state = state.replace(**restored.pop("state"))
    return state, restored, index["meta"]
