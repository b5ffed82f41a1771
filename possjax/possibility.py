"""The maxitive calculus: small pure `jnp` functions, no networks, no training.

Conventions (thesis Section 2.1):

* A possibility distribution over a finite set of hypotheses (atoms, ensemble
  members) is an array `p` with values in [0, 1] along one axis and `max p = 1`
  along that axis ("sup-normalised"). Ignorance is `p = 1` everywhere.
* Every function broadcasts over leading axes, so the same code serves a table of
  per-(state, action) distributions, a batch, an ensemble axis, or a vmapped
  hyperparameter such as the kernel width `sigma` (pass it as an array).
* Products of likelihoods are formed in LOG space and sup-normalised by
  subtracting the maximum log-weight before exponentiating, so losses of order
  1e4 (returns of order 100, squared) neither underflow to 0/0 nor give NaN.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = [
    "gaussian_possibility",
    "log_gaussian_possibility",
    "gaussian_mev_argmax",
    "gaussian_mev",
    "atomic_mev",
    "possibility_measure",
    "necessity_measure",
    "sup_normalise_log",
    "possibilistic_bayes_log",
    "possibilistic_bayes",
    "ema_floor",
    "ema_floor_log",
    "atomic_log_support",
    "atomic_bellman_update",
    "uniform_atoms",
]


# --------------------------------------------------------------------------- Gaussian


def log_gaussian_possibility(q, mu, sigma):
    """log of the Gaussian possibility exp(-(q-μ)²/2σ²) (σ is a standard deviation)."""
    q, mu, sigma = jnp.asarray(q), jnp.asarray(mu), jnp.asarray(sigma)
    return -jnp.square(q - mu) / (2.0 * jnp.square(sigma))


def gaussian_possibility(q, mu, sigma):
    """Gaussian possibility π(q) = exp(-(q-μ)²/2σ²); sup_q π(q) = 1 at q = μ (Section 3.2)."""
    return jnp.exp(log_gaussian_possibility(q, mu, sigma))


def gaussian_mev_argmax(mu, sigma):
    """Lemma 1's maximiser q* = (μ + √(μ² + 4σ²))/2 of q·π(q): the Q̄ that Section 3.2.3 acts on.

    Note the thesis' exact statement: Lemma 1 proves that q* is the point where the
    supremum of g(q) = q·exp(-(q-μ)²/2σ²) is *attained*; Section 3.2.3 and
    Algorithm 1 then use q* itself as the optimistic value Q̄(s, a). The value of
    the supremum, q*·π(q*), is `gaussian_mev`. q* is always > 0 for σ > 0 (also for
    μ < 0), since √(μ²+4σ²) > |μ|.
    """
    mu, sigma = jnp.asarray(mu), jnp.asarray(sigma)
    return 0.5 * (mu + jnp.sqrt(jnp.square(mu) + 4.0 * jnp.square(sigma)))


def gaussian_mev(mu, sigma):
    """The supremum itself, sup_q q·π(q) = q*·exp(-(q*-μ)²/2σ²) with q* from Lemma 1."""
    q_star = gaussian_mev_argmax(mu, sigma)
    return q_star * gaussian_possibility(q_star, mu, sigma)


# ---------------------------------------------------------------------- atoms / sets


def uniform_atoms(v_min: float, v_max: float, n: int, dtype=jnp.float32):
    """N equally spaced atoms q_1 = V_min, ..., q_N = V_max (Section 3.1)."""
    return jnp.linspace(v_min, v_max, n, dtype=dtype)


def atomic_mev(atoms, p, axis: int = -1):
    """Maximum expected value over atoms, sup_j q_j·p(q_j) (Sections 2.1.2 and 3.1.1)."""
    return jnp.max(jnp.asarray(atoms) * jnp.asarray(p), axis=axis)


def possibility_measure(p, mask, axis: int = -1):
    """Induced possibility measure of a set, Π(A) = max_{x∈A} p(x); `mask` marks A.

    The empty set gets Π(∅) = 0, the standard convention (Section 2.1.1 prints
    "P̂(∅) = 1", which contradicts monotonicity and maxitivity; we read it as a typo).
    """
    p = jnp.asarray(p)
    return jnp.max(jnp.where(mask, p, jnp.zeros_like(p)), axis=axis)


def necessity_measure(p, mask, axis: int = -1):
    """Dual necessity N(A) = 1 - Π(complement of A) (Section 2.1.1)."""
    return 1.0 - possibility_measure(p, ~jnp.asarray(mask, bool), axis=axis)


# ------------------------------------------------------------------- Bayes and EMA


def sup_normalise_log(log_w, axis: int = -1):
    """Log-weights shifted so their max along `axis` is 0 (i.e. sup-normalised in log space).

    A slice with no finite entry (all -inf) is mapped to 0 everywhere, i.e. back to
    ignorance, rather than to NaN.
    """
    log_w = jnp.asarray(log_w)
    m = jnp.max(log_w, axis=axis, keepdims=True)
    finite = jnp.isfinite(m)
    out = log_w - jnp.where(finite, m, 0.0)
    return jnp.where(finite, out, jnp.zeros_like(out))


def possibilistic_bayes_log(log_prior, loss, axis: int = -1):
    """log of the possibilistic Bayes posterior p·ℓ / sup(p·ℓ) with likelihood ℓ = exp(-loss).

    Computed as (log p - loss) - max(log p - loss): finite for any finite losses
    (1e4 or larger), with max exactly 0 along `axis`. Entries with prior 0
    (log_prior = -inf) or loss = +inf stay at -inf.
    """
    return sup_normalise_log(jnp.asarray(log_prior) - jnp.asarray(loss), axis=axis)


def possibilistic_bayes(log_prior, loss, axis: int = -1):
    """Possibilistic Bayes update (Sections 2.1.4, 4.2): weights p·ℓ / sup(p·ℓ), ℓ = exp(-loss), in [0, 1], max 1."""
    return jnp.exp(possibilistic_bayes_log(log_prior, loss, axis=axis))


def ema_floor(p_old, p_new, alpha):
    """Possibilistic EMA, max(α·p_old, p_new): no weight drops below α times its old value.

    Section 4.2 (prose) floors the new posterior against the OLD weight p'_i, and we
    follow the prose. Algorithm 2 line 15 writes `p ← p·ℓ/max; p ← max(α p, p)`,
    which floors the new weight against itself and so is a no-op; that reading is
    obtained here with alpha = 0. Since α < 1 and max p_new = 1, the result keeps
    max = 1 and values in [0, 1].
    """
    return jnp.maximum(jnp.asarray(alpha) * jnp.asarray(p_old), jnp.asarray(p_new))


def ema_floor_log(log_p_old, log_p_new, alpha):
    """`ema_floor` in log space: max(log α + log p_old, log p_new).

    For weights kept as logs (ensemble possibilities, which a run of Bayes updates
    drives far below float32's smallest positive number). α = 0 gives log α = -inf,
    i.e. no floor (the Algorithm 2 line 15 reading), as in `ema_floor`.
    """
    alpha = jnp.asarray(alpha, jnp.result_type(float))
    return jnp.maximum(jnp.log(alpha) + jnp.asarray(log_p_old), jnp.asarray(log_p_new))


# ---------------------------------------------------- atomic possibilistic Bellman update


def atomic_log_support(atoms, p_next, reward, discount, sigma, aggregate: str = "sum"):
    """log ℓ_j, the support of each source atom q_j from targets T_k = r + γ q_k (Section 3.1.2).

    ℓ_j = Σ_k p(q_k | s', a*) · exp(-(q_j - T_k)²/2σ²), computed as a logsumexp.

    Shapes: `atoms` [..., N] (or [N]); `p_next` [..., N] is the possibility of the
    next state's chosen action a*; `reward`, `discount` and `sigma` broadcast
    against the leading axes `...`. `discount` is γ·(1 - terminated): at a terminal
    transition every target equals r. `aggregate="max"` replaces the thesis' sum
    over target atoms by the maxitive sup_k (a cheap alternative, not the default).
    """
    atoms = jnp.asarray(atoms)
    reward = jnp.asarray(reward)[..., None]
    discount = jnp.asarray(discount)[..., None]
    sigma = jnp.asarray(sigma)[..., None, None]
    targets = reward + discount * atoms  # [..., N] indexed by k
    log_kernel = log_gaussian_possibility(atoms[..., :, None], targets[..., None, :], sigma)  # [..., j, k]
    terms = jnp.log(jnp.asarray(p_next))[..., None, :] + log_kernel
    if aggregate == "sum":
        return jax.nn.logsumexp(terms, axis=-1)
    if aggregate == "max":
        return jnp.max(terms, axis=-1)
    raise ValueError(f"aggregate must be 'sum' or 'max', got {aggregate!r}")


def atomic_bellman_update(p_sa, p_next, atoms, reward, discount, sigma, alpha, aggregate: str = "sum"):
    """Atomic possibilistic Bellman update (Section 3.1.2): max(α·p, ℓ·p / max_i ℓ_i·p_i).

    `p_sa` [..., N] is p(· | s, a), `p_next` [..., N] is p(· | s', a*) with
    a* = argmax_a' sup_j q_j p(q_j | s', a'); see `atomic_log_support` for the other
    arguments. The product ℓ·p is sup-normalised in log space, then EMA-floored
    against the old p (`ema_floor`). Returns the new p(· | s, a), max 1, in [0, 1].
    """
    log_support = atomic_log_support(atoms, p_next, reward, discount, sigma, aggregate)
    p_sa = jnp.asarray(p_sa)
    p_bayes = possibilistic_bayes(jnp.log(p_sa), -log_support, axis=-1)
    return ema_floor(p_sa, p_bayes, alpha)
