"""A pure-functional ring replay buffer.

Our own rather than flashbax: it is ~30 lines, stores exactly our `Transition`
(terminated and truncated apart), and adds no version coupling to JAX.
"""

from __future__ import annotations

import math

import chex
import jax
import jax.numpy as jnp
from flax import struct

from possjax.types import Transition


@struct.dataclass
class ReplayBuffer:
    data: Transition  # every leaf has a leading axis of length `capacity`
    position: jax.Array  # int32: where the next transition goes
    size: jax.Array  # int32: how many slots hold data
    # Per leaf of `data` (tree order): its last axis's length where the leaf is a bool array stored as packed bits
    # (uint8, 8 cells a byte: MinAtar's 0/1 grids take 1/32 of their float32 size), else 0. Static: not a leaf.
    packed: tuple[int, ...] = struct.field(pytree_node=False, default=())


def init(example: Transition, capacity: int) -> ReplayBuffer:
    """An empty buffer for transitions shaped like `example`; bool arrays (not scalars) are stored as bits."""
    leaves, tree = jax.tree.flatten(example)
    packed = tuple(_bits(x) for x in leaves)
    stores = [jnp.zeros((capacity, *jnp.shape(x)[:-1], math.ceil(n / 8)), jnp.uint8) if n
              else jnp.zeros((capacity, *jnp.shape(x)), jnp.asarray(x).dtype) for x, n in zip(leaves, packed)]
    return ReplayBuffer(jax.tree.unflatten(tree, stores), jnp.zeros((), jnp.int32), jnp.zeros((), jnp.int32),
                        packed if any(packed) else ())


def _bits(x) -> int:
    x = jnp.asarray(x)
    return x.shape[-1] if x.dtype == jnp.bool_ and x.ndim >= 1 else 0


def add(buffer: ReplayBuffer, transition: Transition) -> ReplayBuffer:
    """Write one transition, overwriting the oldest once full."""
    capacity = jax.tree.leaves(buffer.data)[0].shape[0]
    leaves, tree = jax.tree.flatten(transition)
    if buffer.packed:
        leaves = [jnp.packbits(x, axis=-1) if n else x for x, n in zip(leaves, buffer.packed)]

    def write(store, x):
        x = jnp.asarray(x, store.dtype)
        # A leaf shaped unlike the buffer's example fails here, while tracing, not deep in the slice update.
        chex.assert_shape(x, store.shape[1:])
        return jax.lax.dynamic_update_index_in_dim(store, x, buffer.position, 0)

    data = jax.tree.map(write, buffer.data, jax.tree.unflatten(tree, leaves))
    return buffer.replace(data=data, position=(buffer.position + 1) % capacity,
                          size=jnp.minimum(buffer.size + 1, capacity))


def gather(buffer: ReplayBuffer, index: jax.Array) -> Transition:
    """The transitions in slots `index` (any shape), bit-packed leaves unpacked to bool."""
    stores, tree = jax.tree.flatten(buffer.data)
    packed = buffer.packed or (0,) * len(stores)
    return jax.tree.unflatten(tree, [jnp.unpackbits(store[index], axis=-1, count=n).astype(jnp.bool_) if n
                                     else store[index] for store, n in zip(stores, packed)])


def sample(buffer: ReplayBuffer, key: jax.Array, batch_size: int) -> Transition:
    """`batch_size` transitions drawn uniformly, with replacement, from the filled slots."""
    index = jax.random.randint(key, (batch_size,), 0, jnp.maximum(buffer.size, 1))
    return gather(buffer, index)


def capacity(buffer: ReplayBuffer) -> int:
    return jax.tree.leaves(buffer.data)[0].shape[0]


def recent_indices(buffer: ReplayBuffer, key: jax.Array, n: int, window: int) -> jax.Array:
    """`n` slots drawn uniformly, with replacement, among the `window` most recently written."""
    span = jnp.maximum(jnp.minimum(window, buffer.size), 1)
    back = jax.random.randint(key, (n,), 1, span + 1)  # 1 = the newest transition
    return (buffer.position - back) % capacity(buffer)


def observed_returns(buffer: ReplayBuffer, index: jax.Array, gamma: float, horizon: int):
    """The discounted return the buffer holds from each slot in `index` on: G = Σ_k γ^k r_{i+k} over the
    rest of that transition's episode, at most `horizon` transitions.

    One env per seed writes the ring in time order, so an episode's transitions are consecutive slots;
    the walk stops after the first terminated or truncated transition, or at the newest one (an episode
    still running). Returns (G, steps, last): how many transitions G sums and the slot of the last one.
    Its tail is missing unless `buffer.data.terminated[last]`: callers that want it add γ^steps V(s_last').
    """
    k = jnp.arange(horizon)
    slots = (index[:, None] + k) % capacity(buffer)  # [n, horizon]
    available = (buffer.position - index - 1) % capacity(buffer) + 1  # slots from index to the newest
    done = (buffer.data.terminated[slots] | buffer.data.truncated[slots]).astype(jnp.int32)
    ended_before = jnp.cumsum(done, axis=1) - done  # episode ends strictly before step k
    mask = (k < available[:, None]) & (ended_before == 0)
    discount = jnp.asarray(gamma, jnp.float32) ** k
    returns = jnp.sum(jnp.where(mask, discount * buffer.data.reward[slots], 0.0), axis=1)
    steps = mask.sum(axis=1)
    return returns, steps, (index + steps - 1) % capacity(buffer)
