"""Subsampling without replacement that respects a validity mask, with static shapes."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def draw_subsample(key: jax.Array, valid: jax.Array, size: int):
    """Indices of `size` distinct rows, drawn uniformly among the valid rows.

    Each row gets a uniform key and the `size` smallest are taken; invalid rows
    get key 2 (above any uniform), so they are drawn only when fewer than `size`
    rows are valid. The second output, [size] bool, marks the draws that are valid.

    Args:
        key: PRNG key.
        valid: [N] bool.
        size: static number of draws, <= N.
    Returns:
        (indices [size] int32, drawn_valid [size] bool)
    """
    u = jax.random.uniform(key, valid.shape)
    u = jnp.where(valid, u, 2.0)
    neg, idx = jax.lax.top_k(-u, size)
    return idx, neg > -2.0
