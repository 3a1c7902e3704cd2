"""Anomaly detectors as pure, jittable functions: `fit(key, x, ...) -> params`, `score(params, x) -> [N]`.

This package imports nothing from the rest of agpo_jax, so any JAX agent can use it:

    from agpo_jax import detectors
    params = detectors.iforest.fit(key, demo_pairs)      # [N, F]
    anomaly = detectors.iforest.score(params, batch)     # [B] in (0, 1]

`make(name, **settings)` returns a `Detector`, a NamedTuple of the two functions
with the settings bound, in the style of an optax transform.
"""

from __future__ import annotations

import functools
from typing import Any, Callable, NamedTuple

from agpo_jax.detectors import iforest, ocsvm
from agpo_jax.detectors._sampling import draw_subsample


class Detector(NamedTuple):
    """fit(key, x, mask=None) -> params; score(params, x [..., F]) -> [...] in [0, 1]."""

    fit: Callable[..., Any]
    score: Callable[[Any, Any], Any]


DETECTORS = {"iforest": iforest, "ocsvm": ocsvm}


def make(name: str, **settings) -> Detector:
    """A detector with its fit settings bound, e.g. make("iforest", n_trees=100)."""
    if name not in DETECTORS:
        raise ValueError(f"unknown detector {name!r}; choose one of {sorted(DETECTORS)}.")
    module = DETECTORS[name]
    return Detector(functools.partial(module.fit, **settings), module.score)


__all__ = ["Detector", "DETECTORS", "draw_subsample", "iforest", "make", "ocsvm"]
