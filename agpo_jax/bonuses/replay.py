"""A fixed-size ring buffer of rows with a validity mask, for jitted refits."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class RingBuffer:
    data: jax.Array   # [capacity, dim]
    count: jax.Array  # [] rows written so far (saturates the mask at capacity)
    head: jax.Array   # [] next write position

    @property
    def mask(self) -> jax.Array:
        """[capacity] bool: rows holding data."""
        return jnp.arange(self.data.shape[0]) < self.count


def init(capacity: int, dim: int) -> RingBuffer:
    return RingBuffer(jnp.zeros((capacity, dim)), jnp.zeros((), jnp.int32), jnp.zeros((), jnp.int32))


def insert(buffer: RingBuffer, rows: jax.Array) -> RingBuffer:
    """Writes rows [k, dim] at the head, wrapping around (k <= capacity)."""
    capacity = buffer.data.shape[0]
    positions = (buffer.head + jnp.arange(rows.shape[0])) % capacity
    return RingBuffer(buffer.data.at[positions].set(rows),
                      jnp.minimum(buffer.count + rows.shape[0], capacity),
                      (buffer.head + rows.shape[0]) % capacity)


def insert_sample(key: jax.Array, buffer: RingBuffer, rows: jax.Array, k: int) -> RingBuffer:
    """Writes k rows drawn uniformly from rows [N, dim] (all of them, in order, if N <= k)."""
    if rows.shape[0] <= k:
        return insert(buffer, rows)
    return insert(buffer, rows[jax.random.randint(key, (k,), 0, rows.shape[0])])
