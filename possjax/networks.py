"""Neural networks (Flax linen). They know nothing of training."""

from __future__ import annotations

from typing import Sequence

import flax.linen as nn
import jax.numpy as jnp


class MLP(nn.Module):
    """`layers` hidden ReLU layers of width `hidden`, then a linear head of `out` units."""

    hidden: int
    layers: int
    out: int

    @nn.compact
    def __call__(self, x: jnp.ndarray) -> jnp.ndarray:
        for _ in range(self.layers):
            x = nn.relu(nn.Dense(self.hidden)(x))
        return nn.Dense(self.out)(x)


def mlp(cfg: dict, out: int) -> MLP:
    """The MLP an algo config asks for (`hidden`, `layers`)."""
    return MLP(hidden=int(cfg["hidden"]), layers=int(cfg.get("layers", 1)), out=out)


def concat(*xs: Sequence[jnp.ndarray]) -> jnp.ndarray:
    """Concatenate feature vectors along the last axis (e.g. state and action)."""
    return jnp.concatenate(xs, axis=-1)
