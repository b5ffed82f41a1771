"""Bounded pseudo-counts N̂(s, a) of state–action pairs: pure `jnp`, fixed memory (thesis §3.2.1, Ch. 8).

A state is hashed by the signs of a FIXED random projection of its observation
(SimHash: bucket = Σ_k 2^k · [⟨w_k, s⟩ > 0] for `bits` Gaussian directions w_k),
so the table is [2^bits, A] floats whatever the env. Nearby observations share a
bucket (they lie on the same side of every hyperplane through the origin), so
the count generalises like a coarse kernel density.

The agents learn from replay batches, not from env steps, so a batch of B
transitions drawn once every `train_every` env steps adds `train_every / B` per
sample: over its life in the buffer each stored transition is drawn B/train_every
times on average, so the table's total mass grows by one per env step, as visit
counts do.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from possjax.hyper import hyper
from possjax.rules import Choice, Integer

SCALINGS = ("none", "count")
PROJECTION_SEED = 20261214  # the hash is part of the algorithm, not of a run: the same for every seed


def variance_scaling_field():
    """The `variance_scaling` config field of an agent whose target variance these counts can scale."""
    return hyper("none", Choice(SCALINGS),
                 doc="none; count: target variance × 1/(1 + N̂(s,a)), N̂ a hashed pseudo-count (possjax/counts.py)")


def count_bits_field():
    """The `count_bits` config field that goes with `variance_scaling_field`."""
    return hyper(12, Integer(1), doc="variance_scaling=count: SimHash bits, a table of 2^bits × actions counts")


def projection(obs_dim: int, bits: int) -> jax.Array:
    """The fixed hashing directions [obs_dim, bits] (Gaussian, from a constant seed)."""
    return jnp.asarray(np.random.default_rng(PROJECTION_SEED).standard_normal((obs_dim, bits)), jnp.float32)


def table(bits: int, num_actions: int) -> jax.Array:
    """An empty count table [2^bits, A]."""
    return jnp.zeros((2**bits, num_actions), jnp.float32)


def bucket(proj: jax.Array, obs: jax.Array, one_hot: bool = False) -> jax.Array:
    """SimHash bucket of each observation [..., obs_dim] -> [...] int32 in [0, 2^bits). `one_hot`: each observation
    is a one-hot index [...] (`EnvSpec.one_hot_size`), whose projection is proj's row there (0 for -1)."""
    if one_hot:
        index = obs.astype(jnp.int32)
        projected = jnp.where((index >= 0)[..., None], proj[jnp.clip(index, 0, proj.shape[0] - 1)], 0.0)
    else:
        projected = obs.reshape(*obs.shape[:-1], -1).astype(jnp.float32) @ proj
    signs = (projected > 0).astype(jnp.int32)
    return jnp.sum(signs << jnp.arange(proj.shape[-1], dtype=jnp.int32), axis=-1)


def add(counts: jax.Array, proj: jax.Array, obs: jax.Array, action: jax.Array, weight, one_hot: bool = False):
    """counts with `weight` added at each (bucket(obs_b), action_b) of a batch (duplicates add up)."""
    return counts.at[bucket(proj, obs, one_hot), action.astype(jnp.int32)].add(weight)


def lookup(counts: jax.Array, proj: jax.Array, obs: jax.Array, action: jax.Array, one_hot: bool = False):
    """N̂(s_b, a_b) for a batch."""
    return counts[bucket(proj, obs, one_hot), action.astype(jnp.int32)]


def variance_scale(n) -> jax.Array:
    """1 / (1 + N̂): the variance of a mean of N̂ draws is σ²/N̂; +1 keeps an unvisited pair's σ² as it is."""
    return 1.0 / (1.0 + jnp.asarray(n))


def batch_scaler(spec, cfg):
    """For `variance_scaling=count`: (empty table, step); None for `none`.

    step(counts, obs [B, ...], action [B]) -> (counts, 1/(1 + N̂(s_b, a_b)) [B]): the batch is counted
    first (each sample weighs `train_every / batch_size`, see the module docstring), then looked up.
    """
    if cfg.variance_scaling == "none":
        return None
    bits, weight = int(cfg.count_bits), float(cfg.train_every) / float(cfg.batch_size)
    proj, one_hot = projection(spec.obs_size, bits), spec.one_hot_size is not None

    def step(counts, obs, action):
        counts = add(counts, proj, obs, action, weight, one_hot)
        return counts, variance_scale(lookup(counts, proj, obs, action, one_hot))

    return table(bits, spec.num_actions), step
