"""Property tests of the maxitive calculus (possjax/possibility.py).

Random cases are drawn with a fixed numpy seed and checked in one vectorised call
each, so the whole file runs in a few seconds without hypothesis.
"""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from possjax import possibility as poss

RNG_SEED = 1234

# One compile per input shape instead of op-by-op eager dispatch (slow on a loaded 2-core box).
atomic_update = jax.jit(poss.atomic_bellman_update, static_argnames="aggregate")


def _rng(offset=0):
    return np.random.default_rng(RNG_SEED + offset)


def _random_possibility(rng, shape):
    """Random sup-normalised possibility distributions along the last axis (some exact zeros)."""
    p = rng.uniform(0.0, 1.0, shape) ** 3
    p[rng.uniform(size=shape) < 0.1] = 0.0
    idx = rng.integers(0, shape[-1], shape[:-1])
    np.put_along_axis(p, idx[..., None], 1.0, axis=-1)
    return p.astype(np.float32)


def _assert_normalised(p, axis=-1):
    p = np.asarray(p)
    assert np.all(np.isfinite(p))
    assert np.all(p >= 0.0) and np.all(p <= 1.0)
    np.testing.assert_array_equal(np.max(p, axis=axis), 1.0)


# ----------------------------------------------------------------- Gaussian / Lemma 1


def test_gaussian_possibility_peak_and_shape():
    mu, sigma = 1.5, 0.7
    assert float(poss.gaussian_possibility(mu, mu, sigma)) == 1.0
    q = np.linspace(-3, 6, 101)
    expect = np.exp(-((q - mu) ** 2) / (2 * sigma**2))
    np.testing.assert_allclose(poss.gaussian_possibility(q, mu, sigma), expect, rtol=1e-5, atol=1e-7)


def test_closed_form_mev_matches_brute_force_grid():
    """Lemma 1: argmax_q q·π(q) = (μ + √(μ²+4σ²))/2, checked on a fine grid for many (μ, σ), μ < 0 included."""
    rng = _rng()
    n = 120
    mu = rng.uniform(-5.0, 10.0, n)
    mu[:20] = -rng.uniform(0.5, 5.0, 20)  # make sure plenty of negative means
    sigma = rng.uniform(0.2, 5.0, n)
    grid = np.arange(-30.0, 40.0, 1e-3)  # float64 brute force
    g = grid[None, :] * np.exp(-((grid[None, :] - mu[:, None]) ** 2) / (2 * sigma[:, None] ** 2))
    grid_argmax = grid[np.argmax(g, axis=1)]
    grid_max = np.max(g, axis=1)

    q_star = np.asarray(poss.gaussian_mev_argmax(jnp.asarray(mu, jnp.float32), jnp.asarray(sigma, jnp.float32)))
    value = np.asarray(poss.gaussian_mev(jnp.asarray(mu, jnp.float32), jnp.asarray(sigma, jnp.float32)))
    np.testing.assert_allclose(q_star, grid_argmax, atol=2e-3, rtol=1e-5)
    np.testing.assert_allclose(value, grid_max, rtol=1e-4, atol=1e-6)
    assert np.all(q_star > 0)  # optimistic even for negative means
    assert np.all(value <= q_star + 1e-6) and np.all(value > 0)


def test_atomic_mev_over_fine_atoms_approaches_closed_form():
    """The general sup over atoms of q·π(q) converges to the closed form as the atoms get dense."""
    rng = _rng(1)
    mu = jnp.asarray(rng.uniform(-3.0, 5.0, 50), jnp.float32)
    sigma = jnp.asarray(rng.uniform(0.3, 3.0, 50), jnp.float32)
    atoms = poss.uniform_atoms(-20.0, 25.0, 20001)
    p = poss.gaussian_possibility(atoms, mu[:, None], sigma[:, None])  # [50, N]
    np.testing.assert_allclose(poss.atomic_mev(atoms, p), poss.gaussian_mev(mu, sigma), rtol=1e-4, atol=1e-5)


def test_atomic_mev_ignorance_is_v_max():
    atoms = poss.uniform_atoms(-1.0, 3.0, 9)
    assert float(poss.atomic_mev(atoms, jnp.ones(9))) == 3.0


# ---------------------------------------------------------------------- measures


def test_possibility_measure_is_maxitive_and_monotone():
    rng = _rng(2)
    shape = (500, 16)
    p = jnp.asarray(_random_possibility(rng, shape))
    a = jnp.asarray(rng.uniform(size=shape) < 0.3)
    b = jnp.asarray(rng.uniform(size=shape) < 0.3)
    pa, pb = poss.possibility_measure(p, a), poss.possibility_measure(p, b)
    np.testing.assert_array_equal(poss.possibility_measure(p, a | b), jnp.maximum(pa, pb))
    assert np.all(np.asarray(poss.possibility_measure(p, a & b)) <= np.asarray(pa))  # A∩B ⊆ A
    np.testing.assert_array_equal(poss.possibility_measure(p, jnp.ones(shape, bool)), 1.0)  # Π(Ω) = 1
    np.testing.assert_array_equal(poss.possibility_measure(p, jnp.zeros(shape, bool)), 0.0)  # Π(∅) = 0
    nec = np.asarray(poss.necessity_measure(p, a))
    assert np.all(nec <= np.asarray(pa) + 1e-7)  # N(A) <= Π(A) for a normalised p


# --------------------------------------------------------------------- Bayes update


def test_bayes_update_large_losses_finite_normalised():
    """Losses of order 1e4 (returns ~100 squared): naive exp underflows to 0/0; ours stays finite, max 1."""
    rng = _rng(3)
    losses = 1e4 + 1e3 * rng.standard_normal((64, 5))
    naive = np.exp(-losses.astype(np.float32))
    with np.errstate(invalid="ignore"):
        assert np.all(np.isnan(naive / naive.max(axis=1, keepdims=True)))  # the pitfall exists
    p = poss.possibilistic_bayes(jnp.zeros((64, 5)), jnp.asarray(losses, jnp.float32))
    _assert_normalised(p)
    best = np.argmin(losses, axis=1)
    np.testing.assert_array_equal(np.asarray(p)[np.arange(64), best], 1.0)
    assert np.all(np.sum(np.asarray(p) > 0.0, axis=1) >= 1)  # never all zero


def test_bayes_update_axis_argument_and_prior():
    rng = _rng(4)
    losses = jnp.asarray(1e4 * rng.uniform(size=(5, 32)), jnp.float32)  # members on axis 0
    p = poss.possibilistic_bayes(jnp.zeros((5, 32)), losses, axis=0)
    _assert_normalised(p, axis=0)
    np.testing.assert_array_equal(np.argmax(np.asarray(p), axis=0), np.argmin(np.asarray(losses), axis=0))
    # equals the direct formula p·ℓ / max(p·ℓ) where that formula does not underflow
    prior = _random_possibility(rng, (200, 6))
    small = rng.uniform(0.0, 3.0, (200, 6)).astype(np.float32)
    direct = prior * np.exp(-small)
    direct = direct / direct.max(axis=1, keepdims=True)
    with np.errstate(divide="ignore"):
        log_prior = np.log(prior)
    np.testing.assert_allclose(poss.possibilistic_bayes(log_prior, small), direct, rtol=1e-5, atol=1e-6)


class TestBayesUpdateDegenerateInputs(chex.TestCase):
    """Jitted and plain alike: XLA may fuse the inf arithmetic differently from op-by-op dispatch."""

    @chex.variants(with_jit=True, without_jit=True)
    def test_never_nan(self):
        bayes = self.variant(poss.possibilistic_bayes)
        p = bayes(jnp.array([0.0, -jnp.inf, 0.0]), jnp.array([jnp.inf, 1.0, 3.0]))
        np.testing.assert_allclose(p, [0.0, 0.0, 1.0])
        # everything ruled out: back to ignorance rather than 0/0
        np.testing.assert_array_equal(bayes(jnp.zeros(3), jnp.full(3, jnp.inf)), 1.0)


# -------------------------------------------------------------------------- EMA


def test_ema_floor_properties():
    rng = _rng(5)
    p_old = jnp.asarray(_random_possibility(rng, (300, 8)))
    p_new = jnp.asarray(_random_possibility(rng, (300, 8)))
    alpha = jnp.asarray(rng.uniform(0.0, 0.999, (300, 1)), jnp.float32)
    out = poss.ema_floor(p_old, p_new, alpha)
    _assert_normalised(out)
    assert np.all(np.asarray(out) >= np.asarray(alpha * p_old))
    assert np.all(np.asarray(out) >= np.asarray(p_new))
    # alpha = 0 is Algorithm 2's literal (no-op) reading: the plain Bayes posterior
    np.testing.assert_array_equal(poss.ema_floor(p_old, p_new, 0.0), p_new)


# ---------------------------------------------------------- atomic Bellman update


@pytest.mark.parametrize("aggregate", ["sum", "max"])
def test_atomic_update_keeps_normalisation_and_ema_bound(aggregate):
    """Random tables, rewards, discounts (terminal ones too), σ from 1e-3 to 1e2, α in [0, 1)."""
    rng = _rng(6)
    batch, n = 400, 21
    atoms = poss.uniform_atoms(-2.0, 8.0, n)
    p_sa = jnp.asarray(_random_possibility(rng, (batch, n)))
    p_next = jnp.asarray(_random_possibility(rng, (batch, n)))
    reward = jnp.asarray(rng.uniform(-3.0, 3.0, batch), jnp.float32)
    discount = jnp.asarray(np.where(rng.uniform(size=batch) < 0.2, 0.0, rng.uniform(0.0, 0.99, batch)), jnp.float32)
    sigma = jnp.asarray(10.0 ** rng.uniform(-3.0, 2.0, batch), jnp.float32)
    alpha = jnp.asarray(rng.uniform(0.0, 0.99, batch), jnp.float32)[:, None]
    out = atomic_update(p_sa, p_next, atoms, reward, discount, sigma, alpha, aggregate=aggregate)
    _assert_normalised(out)
    assert np.all(np.asarray(out) >= np.asarray(alpha * p_sa))  # never lowered by more than α


def test_atomic_update_repeated_stays_normalised_and_concentrates():
    """Many repeated updates towards a fixed target: stays normalised, never NaN, mode at the target."""
    atoms = poss.uniform_atoms(0.0, 4.0, 41)
    target = 1.3  # r + γ·q with p_next a point mass at q = 1.0
    p_next = jnp.where(jnp.isclose(atoms, 1.0), 1.0, 0.0)

    def body(p, _):
        return poss.atomic_bellman_update(p, p_next, atoms, 0.8, 0.5, 0.05, 0.9), None

    p, _ = jax.lax.scan(body, jnp.ones(41), None, length=2000)
    _assert_normalised(p)
    assert abs(float(atoms[jnp.argmax(p)]) - target) < 0.05
    assert float(jnp.sort(p)[-2]) < 1e-3  # everything else ruled out


def test_atomic_update_vectorised_over_sigma():
    """Leading axes broadcast: a [S] vector of σ gives [S, N] updates equal to one call per σ."""
    atoms = poss.uniform_atoms(0.0, 2.0, 11)
    p = jnp.ones(11)
    sigmas = jnp.array([0.1, 0.5, 2.0])
    batched = atomic_update(p[None], p[None], atoms, 0.5, 0.5, sigmas, 0.9)
    single = jnp.stack([atomic_update(p, p, atoms, 0.5, 0.5, s, 0.9) for s in sigmas])
    np.testing.assert_allclose(batched, single, rtol=1e-6)
    vmapped = jax.jit(jax.vmap(lambda s: poss.atomic_bellman_update(p, p, atoms, 0.5, 0.5, s, 0.9)))(sigmas)
    np.testing.assert_allclose(vmapped, single, rtol=1e-6)
