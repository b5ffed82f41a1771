"""Neural networks (Flax linen). They know nothing of training."""

from __future__ import annotations

from typing import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp


@jax.custom_vjp
def matmul(x: jax.Array, w: jax.Array) -> jax.Array:
    """x [..., in] @ w [in, out], with a weight gradient XLA's CPU backend runs fast.

    Autodiff's weight gradient x^T g contracts the batch axis of both operands, a
    form XLA's CPU dot runs several times slower than a plain [M, K] @ [K, N]
    when the output's last axis is short (measured: 50 µs against 7 µs for a DQN
    head [128, 2]). Then (g^T x)^T is used,
    and an optimisation barrier stops XLA folding the transpose back into the dot.
    Same numbers as x @ w and its autodiff gradient, up to float rounding.
    """
    return x @ w


def _matmul_fwd(x, w):
    return x @ w, (x, w)


def _matmul_bwd(residual, g):
    x, w = residual
    x2, g2 = x.reshape(-1, x.shape[-1]), g.reshape(-1, g.shape[-1])
    # XLA's CPU dot is fast when its output's last axis is the long one: pick that orientation.
    if x2.shape[1] <= g2.shape[1]:
        dw = x2.T @ g2
    else:
        dw = jax.lax.optimization_barrier(g2.T @ x2).T  # [out, in], transposed outside the dot
    return g @ w.T, dw


matmul.defvjp(_matmul_fwd, _matmul_bwd)


def _dot_general(x, w, dimension_numbers, precision=None, preferred_element_type=None):
    """`lax.dot_general` as nn.Dense calls it (contract x's last axis with w's first), via `matmul`."""
    del precision, preferred_element_type
    (contract_x, contract_w), batch = dimension_numbers
    assert contract_x == (x.ndim - 1,) and contract_w == (0,) and batch == ((), ()), dimension_numbers
    return matmul(x, w)


# Hidden activations an algo's `activation` key may name: ReLU (possjax's default) or the logistic
# sigmoid that most networks of the thesis's code use (`qnets.py`).
ACTIVATIONS = {"relu": nn.relu, "sigmoid": nn.sigmoid}


# The variable collection that makes a OneHotDense's kernel a view of some of its rows (`possjax.lazy_rows`).
ROW_VIEW = "one_hot_rows"


class OneHotDense(nn.Module):
    """nn.Dense on a one-hot vector of length `size`, given as the index of its 1 (-1: the all-zero vector).

    The output is the kernel's row at the index plus the bias, which is what the dense product gives (the other
    terms are products with 0), and the kernel's gradient touches that row alone. Its parameters are a Dense's of
    fan-in `size`, named and initialised as one, so both layers start from the same numbers under the same key.
    """

    features: int
    size: int

    @nn.compact
    def __call__(self, index: jnp.ndarray) -> jnp.ndarray:
        # With a ROW_VIEW variable the kernel is a view: its rows are the full kernel's rows `rows` (sorted).
        rows = self.get_variable(ROW_VIEW, "rows") if self.has_variable(ROW_VIEW, "rows") else None
        shape = (self.size if rows is None else rows.shape[-1], self.features)
        kernel = self.param("kernel", nn.initializers.lecun_normal(), shape, jnp.float32)
        bias = self.param("bias", nn.initializers.zeros_init(), (self.features,), jnp.float32)
        index = jnp.asarray(index).astype(jnp.int32)
        position = index if rows is None else jnp.searchsorted(rows, index).astype(jnp.int32)
        row = jnp.take(kernel, jnp.clip(position, 0, shape[0] - 1), axis=0)
        return jnp.where((index >= 0)[..., None], row, 0.0) + bias


class Conv3x3(nn.Module):
    """nn.Conv with a 3×3 kernel and VALID padding, as one matmul of the image's 3×3 patches (im2col).

    The same parameters (kernel [3, 3, C, F], bias [F]) and initialisation as nn.Conv's. On XLA's CPU backend DQN
    trained on MinAtar's 10×10 grids about 5 times faster with it than with nn.Conv (`python -m experiments.bench
    gymnax/Breakout-MinAtar:dqn --seeds 3 -o algo.torso=conv`: 420 against 88 env-steps/s, 2 cores, loaded)."""

    features: int

    @nn.compact
    def __call__(self, image: jnp.ndarray) -> jnp.ndarray:
        height, width, channels = image.shape[-3:]
        kernel = self.param("kernel", nn.initializers.lecun_normal(), (3, 3, channels, self.features), jnp.float32)
        bias = self.param("bias", nn.initializers.zeros_init(), (self.features,), jnp.float32)
        patches = jnp.concatenate([image[..., i:i + height - 2, j:j + width - 2, :] for i in range(3) for j in range(3)],
                                  axis=-1)  # [..., H-2, W-2, 9C], patch order (row, column, channel) as the kernel's
        return patches @ kernel.reshape(9 * channels, self.features) + bias


class MLP(nn.Module):
    """`layers` hidden layers of width `hidden` (`activation`: relu or sigmoid), then a linear head of `out` units.

    Inputs of any dtype are read as float32 (a bool grid is a 0/1 vector); with `one_hot_size` the input is a
    one-hot index (`envs.EnvSpec.one_hot_size`) and the first layer a `OneHotDense`. The layers carry the names
    flax would give them (Dense_0, Dense_1, ...), so the parameters do not depend on which first layer it is."""

    hidden: int
    layers: int
    out: int
    activation: str = "relu"
    one_hot_size: int | None = None
    # With `conv_channels`: the flat input is the image `grid` (height, width, channels), read by one 3×3 VALID
    # convolution with that many filters and a ReLU before the dense layers (MinAtar's DQN torso).
    grid: tuple[int, int, int] | None = None
    conv_channels: int | None = None

    @nn.compact
    def __call__(self, x: jnp.ndarray) -> jnp.ndarray:
        act = ACTIVATIONS[self.activation]
        if self.conv_channels is not None:
            image = jnp.asarray(x, jnp.float32).reshape(*jnp.shape(x)[:-1], *self.grid)
            x = nn.relu(Conv3x3(self.conv_channels, name="Conv_0")(image))
            x = x.reshape(*x.shape[:-3], -1)
        widths = [self.hidden] * self.layers + [self.out]
        for i, width in enumerate(widths):
            if i == 0 and self.one_hot_size is not None:
                x = OneHotDense(width, self.one_hot_size, name="Dense_0")(x)
            else:
                x = nn.Dense(width, dot_general=_dot_general, name=f"Dense_{i}")(jnp.asarray(x, jnp.float32))
            if i < self.layers:
                x = act(x)
        return x


def mlp(cfg, out: int, one_hot_size: int | None = None) -> MLP:
    """The MLP an algo's typed config asks for (`hidden`, `layers`, `activation`); `one_hot_size`: the env spec's."""
    return MLP(hidden=int(cfg.hidden), layers=int(cfg.layers), out=out,
               activation=cfg.activation, one_hot_size=one_hot_size)


def q_network(cfg, out: int, spec) -> MLP:
    """The network of the DQN family on env `spec`: the MLP of `mlp` (`torso: mlp`), or with `torso: conv` one
    convolution of `conv_channels` 3×3 filters on the env's image (`spec.obs_grid`) before it."""
    conv = cfg.torso == "conv"
    return MLP(hidden=int(cfg.hidden), layers=int(cfg.layers), out=out, activation=cfg.activation,
               one_hot_size=spec.one_hot_size, grid=spec.obs_grid if conv else None,
               conv_channels=int(cfg.conv_channels) if conv else None)


def concat(*xs: Sequence[jnp.ndarray]) -> jnp.ndarray:
    """Concatenate feature vectors along the last axis (e.g. state and action)."""
    return jnp.concatenate(xs, axis=-1)
