"""A fixed-size buffer of rows with a validity mask, for jitted refits.

Rows go in as a ring (`insert`: the latest `capacity` rows) or as a reservoir
(`insert_reservoir`, Vitter's Algorithm R: a uniform sample of every row offered so far).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class RingBuffer:
    data: jax.Array   # [capacity, dim]
    count: jax.Array  # [] rows written so far (saturates the mask at capacity)
    head: jax.Array   # [] next write position (a ring); rows offered so far (a reservoir)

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


def reservoir_slots(key: jax.Array, buffer: RingBuffer, k: int) -> jax.Array:
    """Where each of k offered rows goes [k]: row n of all offered is kept with probability
    capacity / (n + 1), in place of a uniformly chosen kept row; `capacity` means dropped.
    Of rows drawing the same slot only the last keeps it, so no two kept rows share a slot:
    a scatter with repeated indices leaves an unspecified one of them, which a GPU need not
    pick the same way in two runs."""
    capacity = buffer.data.shape[0]
    offered = buffer.head + jnp.arange(k)
    slot = jnp.where(offered < capacity, offered,
                     jax.random.randint(key, offered.shape, 0, offered + 1))
    slot = jnp.where(slot < capacity, slot, capacity)
    last = jnp.full(capacity + 1, -1, jnp.int32).at[slot].max(jnp.arange(k, dtype=jnp.int32))
    return jnp.where(last[slot] == jnp.arange(k), slot, capacity)


def insert_reservoir(key: jax.Array, buffer: RingBuffer, rows: jax.Array) -> RingBuffer:
    """Offers rows [k, dim] to the reservoir (`reservoir_slots`)."""
    capacity = buffer.data.shape[0]
    slot = reservoir_slots(key, buffer, rows.shape[0])
    return RingBuffer(buffer.data.at[slot].set(rows, mode="drop"),
                      jnp.minimum(buffer.count + rows.shape[0], capacity),
                      buffer.head + rows.shape[0])
