"""possjax.cpu_linalg: the unrolled small Cholesky and triangular solves against LAPACK (numpy / scipy)."""

import jax
import numpy as np
import pytest
import scipy.linalg

from possjax import cpu_linalg


def spd(rng, n, batch=()):
    a = rng.standard_normal((*batch, n, n))
    return a @ np.swapaxes(a, -1, -2) + n * np.eye(n)


@pytest.mark.parametrize("n", [1, 2, 6, 9, 16])
def test_cholesky_matches_lapack(n):
    a = spd(np.random.default_rng(n), n, batch=(3,)).astype(np.float32)
    ours = np.asarray(jax.jit(cpu_linalg.cholesky)(a))
    np.testing.assert_allclose(ours, np.linalg.cholesky(a.astype(np.float64)), atol=2e-5 * n, rtol=1e-5)
    assert np.all(np.triu(ours, 1) == 0)


def test_cholesky_of_a_matrix_that_is_not_positive_definite_is_nan():
    assert np.isnan(np.asarray(jax.jit(cpu_linalg.cholesky)(-np.eye(3, dtype=np.float32)))).any()


@pytest.mark.parametrize("left_side", [True, False])
@pytest.mark.parametrize("lower", [True, False])
@pytest.mark.parametrize("transpose_a", [True, False])
@pytest.mark.parametrize("unit_diagonal", [True, False])
def test_triangular_solve_matches_scipy(left_side, lower, transpose_a, unit_diagonal):
    rng = np.random.default_rng(0)
    n, k = 9, 4
    a = np.linalg.cholesky(spd(rng, n))
    a = a if lower else a.T
    b = rng.standard_normal((n, k) if left_side else (k, n))
    solve = jax.jit(lambda a, b: cpu_linalg.triangular_solve(
        a, b, left_side=left_side, lower=lower, transpose_a=transpose_a, conjugate_a=False, unit_diagonal=unit_diagonal))
    ours = np.asarray(solve(a.astype(np.float32), b.astype(np.float32)))
    trans = "T" if transpose_a else "N"
    if left_side:
        want = scipy.linalg.solve_triangular(a, b, lower=lower, trans=trans, unit_diagonal=unit_diagonal)
    else:  # X op(a) = b  <=>  op(a)ᵀ Xᵀ = bᵀ
        want = scipy.linalg.solve_triangular(a, b.T, lower=lower, trans="N" if transpose_a else "T",
                                             unit_diagonal=unit_diagonal).T
    np.testing.assert_allclose(ours, want, rtol=1e-4, atol=1e-4)


def test_jax_linalg_on_cpu_uses_them_for_small_matrices_and_lapack_above():
    """After `import possjax` (which installs the lowering), jax.scipy's cho_factor/cho_solve give LAPACK's
    answer both for a small matrix (unrolled: no custom call in the program) and a large one (LAPACK)."""
    rng = np.random.default_rng(1)
    for n, unrolled in [(cpu_linalg.MAX_SIZE, True), (cpu_linalg.MAX_SIZE + 4, False)]:
        a, b = spd(rng, n).astype(np.float32), rng.standard_normal(n).astype(np.float32)
        solve = jax.jit(lambda a, b: jax.scipy.linalg.cho_solve(jax.scipy.linalg.cho_factor(a), b))
        np.testing.assert_allclose(np.asarray(solve(a, b)), np.linalg.solve(a.astype(np.float64), b), rtol=1e-3,
                                   atol=1e-4)
        assert ("custom_call" not in solve.lower(a, b).as_text()) == unrolled
