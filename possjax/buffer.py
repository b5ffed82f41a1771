"""A pure-functional ring replay buffer.

Our own rather than flashbax: it is ~30 lines, stores exactly our `Transition`
(terminated and truncated apart), and adds no version coupling to JAX.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from possjax.agents.base import Transition


class ReplayBuffer(NamedTuple):
    data: Transition  # every leaf has a leading axis of length `capacity`
    position: jax.Array  # int32: where the next transition goes
    size: jax.Array  # int32: how many slots hold data


def init(example: Transition, capacity: int) -> ReplayBuffer:
    """An empty buffer for transitions shaped like `example`."""
    data = jax.tree.map(lambda x: jnp.zeros((capacity, *jnp.shape(x)), jnp.asarray(x).dtype), example)
    return ReplayBuffer(data, jnp.zeros((), jnp.int32), jnp.zeros((), jnp.int32))


def add(buffer: ReplayBuffer, transition: Transition) -> ReplayBuffer:
    """Write one transition, overwriting the oldest once full."""
    capacity = jax.tree.leaves(buffer.data)[0].shape[0]
    data = jax.tree.map(
        lambda store, x: jax.lax.dynamic_update_index_in_dim(store, jnp.asarray(x, store.dtype), buffer.position, 0),
        buffer.data,
        transition,
    )
    return ReplayBuffer(data, (buffer.position + 1) % capacity, jnp.minimum(buffer.size + 1, capacity))


def sample(buffer: ReplayBuffer, key: jax.Array, batch_size: int) -> Transition:
    """`batch_size` transitions drawn uniformly, with replacement, from the filled slots."""
    index = jax.random.randint(key, (batch_size,), 0, jnp.maximum(buffer.size, 1))
    return jax.tree.map(lambda store: store[index], buffer.data)
