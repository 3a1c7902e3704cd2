"""Non-finite guards: what the compiled loop checks every update, and what a host loop reads.

Inside the program, `check` looks at the update's losses, gradient norms, parameters
and observation normaliser; the trainer keeps the last finite state from the first
fault on (`first_fault`). Diverged physics never reaches the update (envs.FiniteGuard
ends those episodes); the trainer reports the share of such steps.

A host loop calls `host_message(metrics)` after each chunk: a fault, or physics that
went non-finite in more than `NONFINITE_LIMIT` of a chunk's env steps, gives the line
to stop the run with, before anything of that chunk is saved.
"""

from __future__ import annotations

from typing import Any, Dict, NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np

# Fault codes are 1 + the index here; 0 is none.
FAULTS = ("policy loss", "value loss", "entropy", "policy gradient norm",
          "value gradient norm", "network parameters", "observation normaliser")
_METRICS = ("train/policy_loss", "train/value_loss", "train/entropy",
            "train/grad_norm_policy", "train/grad_norm_value")
# A chunk whose env steps went non-finite more often than this stops the run: the
# physics is diverging, not hitting a rare bad state.
NONFINITE_LIMIT = 0.01


class Fault(NamedTuple):
    code: jax.Array    # [] int32, 0: none
    update: jax.Array  # [] int32, the update that produced it (-1: none)


def no_fault() -> Fault:
    return Fault(jnp.zeros((), jnp.int32), jnp.full((), -1, jnp.int32))


def _all_finite(tree) -> jax.Array:
    leaves = [jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(tree)
              if jnp.issubdtype(jnp.asarray(x).dtype, jnp.floating)]
    return jnp.all(jnp.stack(leaves)) if leaves else jnp.array(True)


def check(metrics: Dict[str, jax.Array], params: Any, obs_stats: Any) -> jax.Array:
    """[] int32: 0 if every checked quantity is finite, else 1 + the first bad one's index."""
    finite = [jnp.all(jnp.isfinite(metrics[name])) for name in _METRICS]
    finite += [_all_finite(params), _all_finite(obs_stats)]
    bad = ~jnp.stack(finite)
    return jnp.where(bad.any(), jnp.argmax(bad) + 1, 0).astype(jnp.int32)


def first_fault(fault: Fault, code: jax.Array, update: jax.Array) -> Fault:
    """The earlier fault if there was one, else this update's (if any)."""
    new = Fault(code, jnp.where(code > 0, update, -1).astype(jnp.int32))
    return jax.tree.map(lambda old, now: jnp.where(fault.code > 0, old, now), fault, new)


def host_message(metrics: Dict[str, Any]) -> Optional[str]:
    """The reason to stop after a chunk (metrics with any leading [seeds, ...] axes), or None."""
    codes = np.asarray(metrics["guard/fault"])
    if codes.any():
        first = np.unravel_index(int(np.flatnonzero(codes)[0]), codes.shape)
        update = int(np.asarray(metrics["guard/fault_update"])[first])
        seed = f" of seed {first[0]}" if codes.ndim and codes.shape[0] > 1 else ""
        return (f"non-finite {FAULTS[codes[first] - 1]} at update {update}{seed}; the run "
                f"stopped with the state before it")
    share = np.asarray(metrics["guard/nonfinite_share"]).reshape(-1)
    if share.max() > NONFINITE_LIMIT:
        return (f"the physics went non-finite in {100 * share.max():.1f}% of a chunk's env steps "
                f"(more than {100 * NONFINITE_LIMIT:g}%); the run stopped. Lower the learning "
                f"rate, or check the env")
    return None
