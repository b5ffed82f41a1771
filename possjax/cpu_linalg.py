"""Cholesky factorisations and triangular solves of small matrices on CPU, as unrolled arithmetic.

JAX lowers these to LAPACK (potrf, trsm) on CPU. MJX factors its mass matrix and the
Newton solver's Hessian (6x6 on Hopper, 9x9 on Walker2d and HalfCheetah) and solves
with the factors several times per forward pass, 16 forward passes per env step. A
LAPACK call is a custom call, and XLA CPU cannot compile a loop with a custom call
inside into one kernel (`possjax.devices.CPU_XLA_FLAGS`); XLA's own HLO Cholesky
can be inside, but it is a generic blocked loop: 13 µs for a 9x9 factorisation here.
Written out element by element (n(n+1)/2 entries, each a short sum) the same
factorisation is a few hundred fused scalar operations: 0.15 µs.

`install()` makes the CPU lowering of `cholesky` and `triangular_solve` use these for
matrices of at most `MAX_SIZE` rows (any batch shape, real dtypes); larger ones keep
LAPACK. The results equal LAPACK's to float rounding (same algorithm, another
summation order): `tests/test_cpu_linalg.py`. If JAX's internals move, `install`
does nothing.
"""

from __future__ import annotations

import jax.numpy as jnp

MAX_SIZE = 16


def cholesky(a):
    """Lower-triangular L with L Lᵀ = a (..., n, n); NaN entries where a is not positive definite."""
    n = a.shape[-1]
    rows = [[None] * n for _ in range(n)]  # rows[i][j] = L[..., i, j] for j <= i
    for j in range(n):
        diagonal = jnp.sqrt(a[..., j, j] - _dot(rows[j][:j], rows[j][:j]))
        rows[j][j] = diagonal
        for i in range(j + 1, n):
            rows[i][j] = (a[..., i, j] - _dot(rows[i][:j], rows[j][:j])) / diagonal
    zero = jnp.zeros_like(a[..., 0, 0])
    return jnp.stack([jnp.stack([rows[i][j] if j <= i else zero for j in range(n)], -1) for i in range(n)], -2)


def triangular_solve(a, b, *, left_side, lower, transpose_a, conjugate_a, unit_diagonal):
    """X with op(a) X = b (left_side) or X op(a) = b, op(a) = a or aᵀ, a triangular (..., n, n)."""
    del conjugate_a  # real dtypes only (see `install`)
    if not left_side:  # X op(a) = b  <=>  op(a)ᵀ Xᵀ = bᵀ
        x = triangular_solve(a, jnp.swapaxes(b, -1, -2), left_side=True, lower=lower, transpose_a=not transpose_a,
                             conjugate_a=False, unit_diagonal=unit_diagonal)
        return jnp.swapaxes(x, -1, -2)
    m = jnp.swapaxes(a, -1, -2) if transpose_a else a  # solve m x = b, m lower-triangular iff `forward`
    forward = lower != transpose_a
    n = a.shape[-1]
    order = range(n) if forward else range(n - 1, -1, -1)
    x = [None] * n  # x[i] = X[..., i, :]
    done = []
    for i in order:
        row = b[..., i, :] - sum(m[..., i, j, None] * x[j] for j in done)
        x[i] = row if unit_diagonal else row / m[..., i, i, None]
        done.append(i)
    return jnp.stack(x, -2)


def _dot(xs, ys):
    return sum(x * y for x, y in zip(xs, ys))  # 0 (a Python int: keeps the dtype) when empty


def install() -> None:
    """Lower small real Cholesky factorisations and triangular solves on CPU with the functions above."""
    try:
        from jax._src.interpreters import mlir
        from jax._src.lax import linalg
    except ImportError:
        return
    if not all(hasattr(linalg, name) for name in ("_cholesky_cpu_lowering", "_triangular_solve_cpu_lower")):
        return
    unrolled_cholesky = mlir.lower_fun(cholesky, multiple_results=False)
    unrolled_solve = mlir.lower_fun(triangular_solve, multiple_results=False)

    def small(ctx):
        aval = ctx.avals_in[0]
        return aval.shape[-1] <= MAX_SIZE and not jnp.issubdtype(aval.dtype, jnp.complexfloating)

    def cholesky_rule(ctx, operand):
        return (unrolled_cholesky if small(ctx) else linalg._cholesky_cpu_lowering)(ctx, operand)

    def triangular_solve_rule(ctx, a, b, **params):
        return (unrolled_solve if small(ctx) else linalg._triangular_solve_cpu_lower)(ctx, a, b, **params)

    mlir.register_lowering(linalg.cholesky_p, cholesky_rule, platform="cpu")
    mlir.register_lowering(linalg.triangular_solve_p, triangular_solve_rule, platform="cpu")
