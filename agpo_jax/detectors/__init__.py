"""Anomaly detectors as pure, jittable functions: `fit(key, x, ...) -> params`, `score(params, x) -> [N]`.

This package imports nothing from the rest of agpo_jax, so any JAX agent can use it:

    from agpo_jax import detectors
    params = detectors.iforest.fit(key, demo_pairs)      # [N, F]
    anomaly = detectors.iforest.score(params, batch)     # [B] in (0, 1]

`make(name, **settings)` returns a `Detector`, a NamedTuple of the two functions
with the settings bound, in the style of an optax transform. `make(..., unroll=True)`
asks for a score with no loops in it (see `iforest.score`), for accelerators.
"""

from __future__ import annotations

import functools
from typing import Any, Callable, NamedTuple

from agpo_jax.detectors import iforest, ocsvm
from agpo_jax.detectors._sampling import draw_subsample


class Detector(NamedTuple):
    """fit(key, x, mask=None) -> params; score(params, x [..., F]) -> [...] in [0, 1].

    unroll: whether the score was asked to hold no loops; code that wraps `score`
    (AGPO's calibration search) follows it.
    """

    fit: Callable[..., Any]
    score: Callable[[Any, Any], Any]
    unroll: bool = False


DETECTORS = {"iforest": iforest, "ocsvm": ocsvm}


def make(name: str, *, unroll: bool = False, **settings) -> Detector:
    """A detector with its settings bound, e.g. make("iforest", n_trees=100).

    `unroll` goes to the score where the module's score has loops to unroll
    (`SCORE_OPTIONS`; the one-class SVM's has none), the other settings to `fit`.
    """
    if name not in DETECTORS:
        raise ValueError(f"unknown detector {name!r}; choose one of {sorted(DETECTORS)}.")
    if not isinstance(unroll, bool):
        raise ValueError(f"unroll must be True or False; got {unroll!r}.")
    module = DETECTORS[name]
    score = module.score
    if "unroll" in module.SCORE_OPTIONS:
        score = functools.partial(module.score, unroll=unroll)
    return Detector(functools.partial(module.fit, **settings), score, unroll)


__all__ = ["Detector", "DETECTORS", "draw_subsample", "iforest", "make", "ocsvm"]
