"""Host-side input checks, run before anything is traced or compiled.

Inside `jit` the data is abstract and cannot be inspected, so the public `fit`
functions call `check_data` only when they receive concrete arrays.
"""

from __future__ import annotations

import jax
import numpy as np


def is_concrete(x) -> bool:
    """True when `x` holds values (not a tracer), so it can be checked on host."""
    return not isinstance(x, jax.core.Tracer)


def check_data(x, *, name: str = "x", mask=None) -> None:
    """Raises ValueError naming the problem for data a detector cannot fit.

    Args:
        x: [N, F] array of rows to fit on.
        name: what to call the data in the message.
        mask: optional [N] boolean array of valid rows.
    """
    if not is_concrete(x):
        return
    arr = np.asarray(x)
    if arr.ndim != 2:
        raise ValueError(
                f"{name} must be a 2-D array [rows, features]; got shape {arr.shape} "
                f"({arr.ndim}-D). Reshape it, e.g. x.reshape(-1, x.shape[-1]).")
    if arr.shape[0] == 0:
        raise ValueError(f"{name} has zero rows; a detector needs at least one row to fit.")
    if arr.shape[1] == 0:
        raise ValueError(f"{name} has zero features (shape {arr.shape}).")
    if mask is not None and is_concrete(mask):
        m = np.asarray(mask)
        if m.shape != (arr.shape[0],):
            raise ValueError(f"mask must have shape ({arr.shape[0]},) to match {name}; got {m.shape}.")
        if not m.any():
            raise ValueError(f"mask marks no row of {name} as valid; a detector needs at least one row.")
        rows = arr[m.astype(bool)]
    else:
        rows = arr
    if not np.issubdtype(rows.dtype, np.number):
        raise ValueError(f"{name} must be numeric; got dtype {rows.dtype}.")
    bad = ~np.isfinite(rows)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        kind = "NaN" if np.isnan(rows[r, c]) else "inf"
        raise ValueError(
                f"{name} contains {int(bad.sum())} non-finite value(s) ({kind} first at valid row {r}, "
                f"column {c}); drop or impute those rows before fitting.")


def prepare(x, mask=None):
    """Checks the data on host, then returns (x as float32 [N, F], valid rows [N] bool)."""
    import jax.numpy as jnp

    check_data(x, name="x", mask=mask)
    x = jnp.asarray(x, jnp.float32)
    valid = jnp.ones(x.shape[0], bool) if mask is None else jnp.asarray(mask, bool)
    return x, valid
