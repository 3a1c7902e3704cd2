"""Demonstration datasets: (obs, action) pairs with trajectory and source ids.

File format (.npz):
    obs         [N, obs_size] float32
    action      [N, action_size] float32, env actions in [-1, 1]
    trajectory  [N] int, trajectory index of each pair (0 .. n_traj - 1)
    source      [N] int, demonstrator index (0 is Source 1, the best)
    returns     [n_traj] float, the return of each trajectory
    header      a JSON string: {"env": ..., "sources": [{"name", "mean_return", "std_return"}...],
                "version": 1, ...}

`load(path, obs_size, action_size)` checks everything before training starts
and raises `DemoError` naming the file and the problem.
"""

from __future__ import annotations

import dataclasses
import json
import os
import zipfile
from typing import Any, Dict, Optional, Sequence, Tuple

import numpy as np

FORMAT_VERSION = 1
REQUIRED_KEYS = ("obs", "action", "trajectory", "source", "returns", "header")


class DemoError(ValueError):
    """A demonstration file or dataset that can't be used."""


@dataclasses.dataclass(frozen=True)
class Demos:
    obs: np.ndarray
    action: np.ndarray
    trajectory: np.ndarray
    source: np.ndarray
    returns: np.ndarray
    header: Dict[str, Any]

    @property
    def num_pairs(self) -> int:
        return int(self.obs.shape[0])

    @property
    def num_trajectories(self) -> int:
        return int(self.returns.shape[0])

    @property
    def num_sources(self) -> int:
        return int(self.source.max()) + 1 if self.num_pairs else 0

    def trajectory_sources(self) -> np.ndarray:
        """[n_traj] the source of each trajectory."""
        out = np.full(self.num_trajectories, -1, np.int64)
        out[self.trajectory] = self.source
        return out

    def source_counts(self) -> np.ndarray:
        """[n_sources] trajectories per source."""
        return np.bincount(self.trajectory_sources(), minlength=self.num_sources)

    def source_returns(self) -> np.ndarray:
        """[n_sources] mean trajectory return of each source in this set."""
        ts = self.trajectory_sources()
        return np.array([self.returns[ts == s].mean() if np.any(ts == s) else np.nan
                         for s in range(self.num_sources)])

    def mean_return(self) -> float:
        return float(self.returns.mean())

    def pairs(self) -> np.ndarray:
        """[N, obs + act] the state-action pairs A_d is fitted on."""
        return np.concatenate([self.obs, self.action], axis=-1).astype(np.float32)

    def transitions(self) -> Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(obs, action, next_obs, source) of every step whose next step is in the same
        trajectory: the (s, a, s') a bonus scores. A trajectory's last step has no s' here."""
        same = self.trajectory[1:] == self.trajectory[:-1]
        return (self.obs[:-1][same], self.action[:-1][same], self.obs[1:][same],
                self.source[:-1][same])


def validate(demos: Demos, obs_size: Optional[int] = None, action_size: Optional[int] = None,
             name: str = "demos") -> Demos:
    def fail(problem):
        raise DemoError(f"{name}: {problem}")

    if demos.obs.ndim != 2 or demos.action.ndim != 2:
        fail(f"obs and action must be 2-D; got shapes {demos.obs.shape} and {demos.action.shape}")
    n = demos.obs.shape[0]
    if n == 0:
        fail("the dataset is empty (0 state-action pairs)")
    for key in ("action", "trajectory", "source"):
        if getattr(demos, key).shape[0] != n:
            fail(f"'{key}' has {getattr(demos, key).shape[0]} rows but 'obs' has {n}")
    if obs_size is not None and demos.obs.shape[1] != obs_size:
        fail(f"observations have {demos.obs.shape[1]} dimensions but the env expects {obs_size}")
    if action_size is not None and demos.action.shape[1] != action_size:
        fail(f"actions have {demos.action.shape[1]} dimensions but the env expects {action_size}")
    bad = ~np.isfinite(demos.obs).all(1) | ~np.isfinite(demos.action).all(1)
    if bad.any():
        fail(f"{int(bad.sum())} row(s) contain NaN or inf (first at row {int(np.argmax(bad))})")
    if np.abs(demos.action).max() > 1.0 + 1e-6:
        fail(f"actions must lie in [-1, 1] (env actions); max |a| is {np.abs(demos.action).max():.3g}")
    if demos.trajectory.min() < 0 or demos.trajectory.max() >= demos.returns.shape[0]:
        fail(f"trajectory ids must lie in [0, {demos.returns.shape[0]}) to index 'returns'")
    rows = np.bincount(demos.trajectory, minlength=demos.returns.shape[0])
    if (rows == 0).any():
        empty = np.flatnonzero(rows == 0)
        fail(f"{len(empty)} of the {len(rows)} trajectories in 'returns' have no rows "
             f"(first: trajectory {int(empty[0])})")
    low = np.full(len(rows), np.iinfo(np.int64).max)
    high = np.full(len(rows), np.iinfo(np.int64).min)
    np.minimum.at(low, demos.trajectory, demos.source)
    np.maximum.at(high, demos.trajectory, demos.source)
    if (low != high).any():
        fail(f"trajectory {int(np.argmax(low != high))} mixes rows of several sources; "
             f"each trajectory comes from one source")
    present = np.unique(demos.source)
    if present[0] != 0 or len(present) != present[-1] + 1:
        fail(f"source ids must be 0 .. k-1 with every source present; found "
             f"{', '.join(map(str, present[:8].tolist()))}{' ...' if len(present) > 8 else ''}")
    if not np.isfinite(demos.returns).all():
        fail("'returns' contains NaN or inf")
    return demos


def save(path: str, demos: Demos) -> None:
    """Writes atomically (a temporary file, then a rename)."""
    header = dict(demos.header, version=FORMAT_VERSION)
    tmp = f"{path}.tmp.npz"
    np.savez_compressed(tmp, obs=demos.obs.astype(np.float32), action=demos.action.astype(np.float32),
                        trajectory=demos.trajectory.astype(np.int32),
                        source=demos.source.astype(np.int32),
                        returns=demos.returns.astype(np.float32), header=np.array(json.dumps(header)))
    os.replace(tmp, path)


def load(path: str, obs_size: Optional[int] = None, action_size: Optional[int] = None) -> Demos:
    """Reads and validates a dataset; raises DemoError naming `path` and the problem."""
    if not os.path.exists(path):
        raise DemoError(f"{path}: no such demonstration file")
    if not zipfile.is_zipfile(path):  # np.load would call a text file "pickled data"
        raise DemoError(f"{path}: not an .npz archive (write it with numpy.savez or "
                        f"agpo_jax.demos.save)")
    try:
        with np.load(path, allow_pickle=False) as data:
            missing = [k for k in REQUIRED_KEYS if k not in data.files]
            if missing:
                raise DemoError(f"{path}: missing key(s) {', '.join(missing)}; a demo file needs "
                                f"{', '.join(REQUIRED_KEYS)}")
            arrays = {k: np.asarray(data[k]) for k in REQUIRED_KEYS}
    except DemoError:
        raise
    except Exception as error:  # a corrupt or non-npz file
        raise DemoError(f"{path}: not a readable .npz demonstration file ({error})") from error
    try:
        header = json.loads(str(arrays.pop("header")))
    except json.JSONDecodeError as error:
        raise DemoError(f"{path}: the 'header' is not valid JSON ({error})") from error
    if not isinstance(header, dict):
        raise DemoError(f"{path}: the 'header' must be a JSON object, not {type(header).__name__}")
    for key, array in arrays.items():
        if array.dtype.kind not in "biuf":
            raise DemoError(f"{path}: '{key}' holds {array.dtype} values, not numbers")
    demos = Demos(obs=arrays["obs"].astype(np.float32), action=arrays["action"].astype(np.float32),
                  trajectory=arrays["trajectory"].astype(np.int64),
                  source=arrays["source"].astype(np.int64),
                  returns=arrays["returns"].astype(np.float32), header=header)
    return validate(demos, obs_size, action_size, name=path)


def from_trajectories(obs: Sequence[np.ndarray], actions: Sequence[np.ndarray],
                      sources: Sequence[int], returns: Sequence[float],
                      header: Dict[str, Any]) -> Demos:
    """Builds a dataset from per-trajectory arrays ([T_i, obs], [T_i, act])."""
    traj_ids = np.concatenate([np.full(len(o), i) for i, o in enumerate(obs)])
    source_ids = np.concatenate([np.full(len(o), s) for o, s in zip(obs, sources)])
    return Demos(np.concatenate(obs).astype(np.float32), np.concatenate(actions).astype(np.float32),
                 traj_ids, source_ids, np.asarray(returns, np.float32), dict(header))


def select_trajectories(demos: Demos, chosen: Sequence[int]) -> Demos:
    """The subset made of trajectories `chosen`, renumbered 0..k-1 in that order."""
    chosen = np.asarray(chosen, np.int64)
    new_id = np.full(demos.num_trajectories, -1)
    new_id[chosen] = np.arange(len(chosen))
    keep = np.isin(demos.trajectory, chosen)
    order = np.argsort(new_id[demos.trajectory[keep]], kind="stable")
    return Demos(demos.obs[keep][order], demos.action[keep][order],
                 new_id[demos.trajectory[keep]][order], demos.source[keep][order],
                 demos.returns[chosen], dict(demos.header))


def mix(pool: Demos, counts: Sequence[int], seed: int = 0) -> Demos:
    """Draws counts[s] trajectories of each source s from `pool`, without replacement."""
    counts = list(counts)
    ts = pool.trajectory_sources()
    if len(counts) != pool.num_sources:
        raise DemoError(f"demo mix names {len(counts)} sources but the pool has "
                        f"{pool.num_sources}: give a count for every source")
    rng = np.random.default_rng(seed)
    chosen = []
    for s, c in enumerate(counts):
        available = np.flatnonzero(ts == s)
        if c > len(available):
            raise DemoError(f"demo mix asks for {c} trajectories of source {s + 1} but the pool "
                            f"has {len(available)}")
        chosen.extend(rng.choice(available, size=c, replace=False).tolist())
    out = select_trajectories(pool, chosen)
    return dataclasses.replace(out, header=dict(out.header, mix=counts))

