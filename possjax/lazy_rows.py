"""Training a one-hot first layer row by row (`lazy_rows: true`): lazy Adam and an exact lazy Polyak target.

With a one-hot observation (DeepSea's N×N grid, `EnvSpec.one_hot_size`) the first layer's kernel has one row
per state, and a batch of B transitions reads at most 2B of them (its observations and next observations). Dense Adam and the dense Polyak update still
pass over every row at every update: at N = 50 that is 2,500 rows × 128, several times the cost of the rest of
the update. With `lazy_rows` no step of an update touches more than the rows its batch reads:

- the gradient is taken with respect to a view of the kernel, the rows the batch's observations index;
- Adam steps those rows only, with the global step count in its bias correction (LazyAdam in TensorFlow
  Addons, SparseAdam in PyTorch). This is the one difference from dense Adam, whose momentum keeps moving a
  row for a while after its last gradient;
- the target network's rows follow Polyak's rule exactly. A row whose online weights w have not changed since
  update k has the target w + (1 - τ)^(t - k) (target_k - w) at update t: it is computed so where a batch
  reads it, and written only where Adam changed w.

Every other parameter (the bias, the later layers) is trained as before. `DENSE` is the standard path, the
one every agent takes without `lazy_rows`: the same calls as before, so the same numbers bit for bit.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from possjax import optim
from possjax.networks import ROW_VIEW

# Where the first layer's kernel sits in a flax MLP's variables (`networks.MLP` names its layers as flax does);
# optimiser moments mirror the params tree, so their kernel leaves end with the same keys.
KERNEL = ("params", "Dense_0", "kernel")


class RowClock(NamedTuple):
    """When each row's target was last brought up to date, counted in updates."""

    last: jax.Array  # [S] int32
    updates: jax.Array  # () int32: updates done


def _is_kernel(path) -> bool:
    return tuple(getattr(k, "key", None) for k in path)[-len(KERNEL):] == KERNEL


def _take(x: jax.Array, rows: jax.Array) -> jax.Array:
    """The rows of x (along its row axis, -2; a leading member axis stays); row S reads zeros."""
    return jnp.take(x, rows, axis=x.ndim - 2, mode="fill", fill_value=0)


def _put(x: jax.Array, rows: jax.Array, values: jax.Array) -> jax.Array:
    """x with `values` written at `rows` (along axis -2); writes at row S are dropped."""
    return x.at[..., rows, :].set(values, mode="drop")


def _on_kernels(fn, *trees):
    """fn(leaves...) on the first-layer kernel leaves, the first tree's leaf elsewhere."""
    return jax.tree_util.tree_map_with_path(lambda path, x, *rest: fn(x, *rest) if _is_kernel(path) else x,
                                            *trees)


class Dense:
    """The standard path: the whole gradient, Adam and Polyak on every parameter."""

    def init(self):
        return None

    def target(self, state, batch, tau):
        """The target network's variables, for its forward pass on `batch.next_obs`."""
        return state.target_params

    def value_and_grad(self, loss_fn, params, obs):
        return jax.value_and_grad(loss_fn, has_aux=True)(params)

    def learn(self, update, state, grads, tau):
        """One optimiser step (`update`: a GradientTransformation's), then one Polyak step of the target."""
        params, opt_state = optim.step(update, state.params, grads, state.opt_state)
        target_params = optim.polyak(params, state.target_params, tau)
        return state._replace(params=params, target_params=target_params, opt_state=opt_state)


DENSE = Dense()


class LazyRows(Dense):
    """The row-wise path for a one-hot observation of `size` states and batches of `batch_size` transitions.

    The methods take agent states with `params`, `target_params`, `opt_state` and `rows` (a `RowClock`) fields,
    and `Transition` batches whose observations are one-hot indices (-1: the all-zero observation, which reads no
    row). The loss must read the online network on `batch.obs` alone, as every DQN-family loss does.

    The target kernel is stored lazily: a row holds its value at update `rows.last`, and `up_to_date` gives
    every row's value now. Rows whose online weights did not change need no Polyak step written: the stored row
    and the rule above already give it, so only the rows Adam stepped are written."""

    def __init__(self, size: int, batch_size: int):
        self.size = size
        self.view_size = min(batch_size, size)  # distinct rows a batch's observations can index

    def _rows(self, index: jax.Array) -> jax.Array:
        index = index.reshape(-1).astype(jnp.int32)
        return jnp.where(index >= 0, index, self.size)

    def _decay(self, clock: RowClock, rows: jax.Array, tau) -> jax.Array:
        """(1 - τ)^(updates since each row's target was written), as a column."""
        lag = clock.updates - jnp.take(clock.last, rows, mode="fill", fill_value=0)
        return ((1.0 - tau) ** lag.astype(jnp.float32))[:, None]

    def _now(self, clock: RowClock, target: jax.Array, online: jax.Array, rows: jax.Array, tau) -> jax.Array:
        """The target kernel's `rows` at this update, from the stored ones and the online rows `online`."""
        return online + self._decay(clock, rows, tau) * (_take(target, rows) - online)

    def init(self):
        return RowClock(jnp.zeros((self.size,), jnp.int32), jnp.zeros((), jnp.int32))

    def target(self, state, batch, tau):
        """A view of the target network holding the rows `batch.next_obs` reads, brought up to date."""
        rows = jnp.sort(self._rows(batch.next_obs))
        view = _on_kernels(lambda t, p: self._now(state.rows, t, _take(p, rows), rows, tau), state.target_params,
                           state.params)
        return _with_marker(view, rows)

    def up_to_date(self, state, tau):
        """The whole target network now (every row passed over: for inspection, not for training)."""
        rows = jnp.arange(self.size)
        return _on_kernels(lambda t, p: _put(t, rows, self._now(state.rows, t, _take(p, rows), rows, tau)),
                           state.target_params, state.params)

    def value_and_grad(self, loss_fn, params, obs):
        """((loss, aux), grads): grads holds the gradient at the view's rows, the rows and the view itself."""
        rows = jnp.unique(self._rows(obs), size=self.view_size, fill_value=self.size)  # sorted, S last
        view = _on_kernels(lambda k: _take(k, rows), params)
        (loss, aux), grads = jax.value_and_grad(lambda p: loss_fn(_with_marker(p, rows)), has_aux=True)(view)
        return (loss, aux), (grads, rows, view)

    def learn(self, update, state, grads, tau):
        """Adam on the view's rows of the kernel (their moments too) and on every other parameter; then Polyak
        on the target rows Adam stepped (and on every other leaf)."""
        grads, rows, view = grads
        opt_view = _on_kernels(lambda x: _take(x, rows), state.opt_state)
        new_view, new_opt_view = optim.step(update, view, grads, opt_view)
        back = lambda full, new: jax.tree_util.tree_map_with_path(
            lambda path, f, n: _put(f, rows, n) if _is_kernel(path) else n, full, new)

        def polyak(path, target, old, new):
            if not _is_kernel(path):
                return optim.polyak(new, target, tau)
            return _put(target, rows, optim.polyak(new, self._now(state.rows, target, old, rows, tau), tau))

        target = jax.tree_util.tree_map_with_path(polyak, state.target_params, view, new_view)
        updates = state.rows.updates + 1
        return state._replace(params=back(state.params, new_view), opt_state=back(state.opt_state, new_opt_view),
                              target_params=target,
                              rows=RowClock(state.rows.last.at[rows].set(updates, mode="drop"), updates))


def _with_marker(variables: dict, rows: jax.Array) -> dict:
    """`variables` (their first kernel a view of `rows`) with the marker that tells `OneHotDense` so."""
    kernel = variables["params"]["Dense_0"]["kernel"]
    return {**variables, ROW_VIEW: {"Dense_0": {"rows": jnp.broadcast_to(rows, kernel.shape[:-2] + rows.shape)}}}


def of(spec, cfg) -> Dense:
    """The path an agent trains its first layer by: `LazyRows` with `lazy_rows: true`, else `DENSE`."""
    if cfg.lazy_rows:
        return LazyRows(int(spec.one_hot_size), int(cfg.batch_size))
    return DENSE
