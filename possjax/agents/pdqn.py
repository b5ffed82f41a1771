"""Mean–Variance Possibilistic DQN (thesis Section 3.2, Algorithm 1).

The network outputs a mean μ(s, a) and a log-variance log σ²(s, a) per action,
read as the Gaussian possibility exp(-(q-μ)²/2σ²) over the return. The target
bootstraps both: a' = argmax μ(s', ·; θ⁻), μ_tgt = r + γ μ⁻(s', a'),
σ²_tgt = γ² σ²⁻(s', a'); at terminal transitions σ²_tgt is 0, so it is floored.
With `variance_scaling=count` (Ch. 8) σ²_tgt is first divided by 1 + N̂(s, a), a
hashed pseudo-count kept in the state (`possjax.counts`). The action rules are
listed at `action_scores`.
"""

from __future__ import annotations

from typing import ClassVar, NamedTuple

import jax
import jax.numpy as jnp
import optax

from possjax import counts as pseudo_counts
from possjax import lazy_rows, optim
from possjax.agents import dqn
from possjax.agents.base import Agent
from possjax.types import Transition
from possjax.hyper import config, hyper, typed
from possjax.networks import q_network
from possjax.possibility import gaussian_mev, gaussian_mev_argmax
from possjax.rules import RATE, Choice, Real

ACTION_RULES = ("mev", "logvar", "greedy", "mev_sup", "mev_sup_relative", "std")
LOSSES = ("kl", "w2", "mse_var", "nll")


def var_floor_field():
    """The `var_floor` config field of an agent with MV-PDQN's target variance (pdqn's, mv_ensemble's)."""
    return hyper(1.0e-2, RATE, traced=True, doc="floor of the target variance (it is 0 at terminal transitions)")


@config
class PDQNConfig(dqn.DQNConfig):
    """Mean–Variance Possibilistic DQN (thesis Section 3.2, Algorithm 1); shares DQN's loop settings."""

    name: ClassVar[str] = "pdqn"
    loss: str = hyper("kl", Choice(LOSSES),
                      doc="kl (the thesis's choice) or w2; the thesis code's \"Dkl\" is mse_var, (μ - μ_tgt)² + σ², "
                          "and its \"Wasserstein\" is nll, the Gaussian NLL ½ log 2πσ² + (μ_tgt - μ)²/2σ² (both "
                          "ignore σ²_tgt)")
    action_selection: str = hyper("mev", Choice(ACTION_RULES),
                                  doc="mev: q* = (μ + √(μ² + 4σ²))/2 (thesis); mev_sup: q*·f(q*), the supremum "
                                      "itself; mev_sup_relative: b + sup_q (q-b) f(q), b = min_a μ(s,a) "
                                      "(shift-invariant); logvar: μ + β log σ²; std: μ + β σ (defined in the thesis "
                                      "code, unused by it); greedy: μ")
    beta: float = hyper(0.25, Real(), traced=True,
                        doc="weight of log σ² (logvar) or σ (std) (thesis: 0.25, 0.5; its code also ran -0.25 and "
                            "0); negative values (pessimism) are meaningful")
    var_floor: float = var_floor_field()
    variance_scaling: str = pseudo_counts.variance_scaling_field()
    count_bits: int = pseudo_counts.count_bits_field()


CONFIGS = {"pdqn": PDQNConfig}
LOG_VAR_RANGE = (-20.0, 20.0)  # keeps exp(log σ²) finite whatever the network outputs

# The numeric keys some code path never reads, and the choices that read them (possjax.agents.base):
# β weighs log σ² or σ in those two action rules only (`action_scores`); var_floor floors σ²_tgt,
# which the mse_var and nll losses ignore (`LOSS_FNS`).
READ_ONLY_WITH = {
    "beta": {"action_selection": ("logvar", "std")},
    "var_floor": {"loss": ("kl", "w2")},
}


class CountedState(NamedTuple):
    """The pdqn state with `variance_scaling=count` (with `none` it is `dqn.DQNState`, as it always was)."""

    params: dict
    target_params: dict
    opt_state: optax.OptState
    counts: jax.Array  # [2^count_bits, A] pseudo-counts N̂(s, a), `possjax.counts`
    rows: lazy_rows.RowClock | None = None  # with lazy_rows, else None


def check(spec, cfg) -> None:
    cfg = typed(CONFIGS, cfg)
    dqn.check(spec, cfg)


def action_scores(mu, log_var, rule: str, beta: float = 0.0):
    """The value each action is ranked by (Section 3.2.3); actions on the last axis.

    * `mev`: Lemma 1's q* = (μ + √(μ² + 4σ²))/2, the maximiser of q·f(q), as the thesis and its code act.
    * `mev_sup`: the maximum expected value itself, Q̄ = sup_q q·f(q) = q*·f(q*), which is what Section 3.2.3
      (and Ê(x) = sup x·p̂(x), Section 2.1) defines. q* and q*f(q*) rank differently: (μ, σ) = (0, 1) has
      q* = 1 but q*f(q*) ≈ 0.61, while (0.8, 0.1) has ≈ 0.81 for both.
    * `mev_sup_relative`: the same supremum on returns measured from the state's baseline b(s) = min_a μ(s, a),
      Q̄ = b + sup_q (q - b)·f(q). Neither q* nor q*f(q*) is shift-invariant: both are > 0 for every μ, so
      where all returns are negative they rank actions by σ rather than by μ (sup_q q f(q) → 0⁺ as μ → -∞
      for any σ). Measured from b(s) every action's mean is ≥ 0, the regime in which the maxitive
      expectation reads as an optimistic value, and adding c to every return adds c to every score.
    * `logvar`: μ + β log σ² (also what the thesis's code runs, `mean_logvar_actionselection`); `greedy`: μ.
    * `std`: μ + β σ, the code's `select_action_uncertainty_aware` (defined there, run by none of its experiments).
    """
    if rule == "mev":  # closed-form maximum expected value (μ + √(μ² + 4σ²))/2, Lemma 1
        return gaussian_mev_argmax(mu, jnp.exp(0.5 * log_var))
    if rule == "mev_sup":
        return gaussian_mev(mu, jnp.exp(0.5 * log_var))
    if rule == "mev_sup_relative":
        baseline = jnp.min(mu, axis=-1, keepdims=True)
        return baseline + gaussian_mev(mu - baseline, jnp.exp(0.5 * log_var))
    if rule == "logvar":  # μ + β log σ²
        return mu + beta * log_var
    if rule == "std":  # μ + β σ
        return mu + beta * jnp.exp(0.5 * log_var)
    return mu


def kl_loss(mu, var, mu_tgt, var_tgt):
    """D_KL(N(μ, σ²) ‖ N(μ_tgt, σ²_tgt)), Algorithm 1 line 15 (online first, target second)."""
    return 0.5 * (jnp.log(var_tgt / var) + var / var_tgt + jnp.square(mu - mu_tgt) / var_tgt - 1.0)


def w2_loss(mu, var, mu_tgt, var_tgt):
    """Squared Wasserstein-2 distance (μ - μ_tgt)² + (σ - σ_tgt)² (Section 3.2.2)."""
    return jnp.square(mu - mu_tgt) + jnp.square(jnp.sqrt(var) - jnp.sqrt(var_tgt))


def mse_var_loss(mu, var, mu_tgt, var_tgt):
    """(μ - μ_tgt)² + σ²: the thesis code's "Dkl" loss (`loss_func.py`, distributional_qn_loss). The target
    variance is not used, so σ² is only ever pushed down, whatever the returns' spread."""
    del var_tgt
    return jnp.square(mu - mu_tgt) + var


def nll_loss(mu, var, mu_tgt, var_tgt):
    """½ log(2π σ²) + (μ_tgt - μ)² / 2σ²: the code's "Wasserstein" loss, which is the Gaussian negative
    log-likelihood of the target mean under N(μ, σ²) (not a Wasserstein distance); σ²_tgt is not used."""
    del var_tgt
    return 0.5 * (jnp.log(2.0 * jnp.pi * var) + jnp.square(mu_tgt - mu) / var)


LOSS_FNS = {"kl": kl_loss, "w2": w2_loss, "mse_var": mse_var_loss, "nll": nll_loss}


def split_heads(out, num_actions: int):
    """(μ, log σ²) [..., A] from a network output [..., 2A]; log σ² clipped to LOG_VAR_RANGE."""
    mu, log_var = out[..., :num_actions], out[..., num_actions:]
    return mu, jnp.clip(log_var, *LOG_VAR_RANGE)


def take(x, action):
    """x[..., a] for actions [...] (the value of the chosen action along the last axis)."""
    return jnp.take_along_axis(x, action[..., None].astype(jnp.int32), -1)[..., 0]


def mv_target(next_mu, next_log_var, reward, terminated, gamma: float, var_floor: float, var_scale=None):
    """MV-PDQN targets μ_tgt = r + γ μ⁻(s', a'), σ²_tgt = max(γ² σ²⁻(s', a') · scale, floor), gradients stopped.

    `next_mu`, `next_log_var` are the target heads already taken at a'; reward and terminated broadcast
    against them (e.g. [B, 1] against an ensemble's [B, N]). `var_scale` (None: 1) is the count scaling
    1/(1 + N̂(s, a)) of `variance_scaling=count`: the better visited the pair, the tighter its target.
    """
    mu_tgt = dqn.td_target(reward, terminated, next_mu, gamma)
    alive = 1.0 - terminated.astype(jnp.float32)  # nothing left to be uncertain about after termination
    var_tgt = alive * gamma**2 * jnp.exp(next_log_var)
    if var_scale is not None:
        var_tgt = var_tgt * var_scale
    return jax.lax.stop_gradient((mu_tgt, jnp.maximum(var_tgt, var_floor)))


def make(spec, cfg) -> Agent:
    cfg = typed(CONFIGS, cfg)
    num_actions = spec.num_actions
    net = q_network(cfg, 2 * num_actions, spec)
    optimiser = optim.adam(cfg)
    gamma, tau, epsilon = cfg.gamma, cfg.tau, cfg.epsilon
    rule, beta, var_floor = cfg.action_selection, cfg.beta, cfg.var_floor
    loss_fn_of = LOSS_FNS[cfg.loss]
    scaler = pseudo_counts.batch_scaler(spec, cfg)
    rows = lazy_rows.of(spec, cfg)

    def heads(params, obs):
        return split_heads(net.apply(params, obs), num_actions)

    def init(key):
        params = net.init(key, jnp.zeros(spec.obs_shape, jnp.float32))
        if scaler is not None:
            return CountedState(params, params, optimiser.init(params), scaler[0], rows.init())
        return dqn.DQNState(params, params, optimiser.init(params), rows.init())

    def act(state, obs, key, explore):
        greedy = jnp.argmax(action_scores(*heads(state.params, obs), rule, beta), axis=-1)
        return dqn.epsilon_greedy(key, greedy, num_actions, epsilon) if explore else greedy.astype(jnp.int32)

    def update(state, batch: Transition, key):
        next_mu, next_log_var = heads(rows.target(state, batch, tau), batch.next_obs)
        next_action = jnp.argmax(next_mu, axis=-1)
        extra, var_scale = {}, None
        if scaler is not None:
            extra["counts"], var_scale = scaler[1](state.counts, batch.obs, batch.action)
        mu_tgt, var_tgt = mv_target(take(next_mu, next_action), take(next_log_var, next_action), batch.reward,
                                    batch.terminated, gamma, var_floor, var_scale)

        def loss_fn(params):
            mu, log_var = heads(params, batch.obs)
            mu, log_var = take(mu, batch.action), take(log_var, batch.action)
            return jnp.mean(loss_fn_of(mu, jnp.exp(log_var), mu_tgt, var_tgt)), (mu, log_var)

        (loss, (mu, log_var)), grads = rows.value_and_grad(loss_fn, state.params, batch.obs)
        metrics = {"loss": loss, "q_mean": mu.mean(), "log_var_mean": log_var.mean()}
        return rows.learn(optimiser.update, state._replace(**extra), grads, tau), metrics

    return Agent(init=init, act=act, update=update)
