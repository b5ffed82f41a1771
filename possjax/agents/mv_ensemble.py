"""Possibilistic ensemble of mean–variance networks (thesis Chapter 8, future work).

"The mean–variance network would model aleatoric uncertainty, while epistemic
uncertainty could be captured by the ensemble." N members i = 1..N (`size`), each
an MV-PDQN network (Section 3.2) with heads μ_i(s, a) and log σ²_i(s, a), read as
the Gaussian possibility f_i(q | s, a) = exp(-(q - μ_i)²/2σ_i²), and a possibility
weight p_i over members (max_i p_i = 1, ignorance p = 1 at the start), as in
Chapter 4. Members are one stacked pytree and one vmap, as in `ensemble`.

Targets (`target`), for a transition (s, a, r, s'):

* `independent`: a'_i = argmax_a' μ_i⁻(s', a'), μ_tgt,i = r + γ μ_i⁻(s', a'_i),
  σ²_tgt,i = γ² σ²_i⁻(s', a'_i) (Algorithm 1 per member);
* `conservative`: a' = argmax_a' min_j μ_j⁻(s', a'), μ_tgt = r + γ min_j μ_j⁻(s', a')
  shared, σ²_tgt,i = γ² σ²_i⁻(s', a') (the 4.1.2 target on the means).

σ²_tgt is 0 past termination and floored at `var_floor`; with
`variance_scaling=count` it is first divided by 1 + N̂(s, a) (`possjax.counts`).
Each member minimises the MV-PDQN loss (`loss`: kl or w2, `pdqn.LOSS_FNS`).

Possibility update (`possibility_update`: bayes / ema / none, the Chapter 4 code,
`ensemble.update_log_possibility`) with the likelihood of the targets under
member i taken as the possibility that the member's distribution and the
target's describe the same return, i.e. the height of their intersection:

    ℓ_i = sup_q min(f_i(q | s, a), f_tgt,i(q)) = exp(-(μ_i - μ_tgt,i)² / 2(σ_i + σ_tgt,i)²),

combined over the batch as in Chapter 4, L_i = mean_B (μ_i - μ_tgt,i)²/2(σ_i + σ_tgt,i)²
and ℓ_i = exp(-L_i). A member is not judged only on its mean: one that
claims a tight σ_i around a wrong μ_i loses possibility faster than one whose
wider σ_i admits the target.

Members whose possibility stays below `resample_below` are resampled as in
`ensemble` (`ensemble.resample_members`).

Action rule (`action_selection=disagreement`):

    Q̄(s, a) = m(s, a) + κ d(s, a),   m = Σ_i p_i μ_i / Σ_i p_i,
    d² = Σ_i p_i (μ_i - m)² / Σ_i p_i,

a = argmax_a Q̄(s, a), ε-greedy on top when exploring; `mean` is κ = 0. Why:
the spread d of the plausible members' means is epistemic — it is there because
the members have not seen enough data to agree, and it shrinks as they are
trained on the same targets — so it is the optimism that should drive
exploration and that vanishes once the pair is known. σ_i is aleatoric — the
return's own spread, which no amount of data removes — so it is deliberately
absent from Q̄: the thesis's MEV (μ + √(μ² + 4σ²))/2 grows with σ and so keeps
sending MV-PDQN towards noisy actions in stochastic environments (Chapter 7's
StochasticCartPole result, Chapter 8's diagnosis). The weights p_i enter both m
and d, so impossible members neither pull the value nor inflate the bonus. m + κd
is shift-invariant (adding c to every return adds c to every Q̄), unlike
max_i p_i Q_i (4.3.1) or the MEV, which depend on where 0 is.
"""

from __future__ import annotations

from typing import ClassVar, NamedTuple

import jax
import jax.numpy as jnp
import optax

from possjax import counts as pseudo_counts
from possjax import lazy_rows, optim
from possjax.agents import dqn, ensemble, pdqn
from possjax.agents.base import Agent
from possjax.types import Transition
from possjax.hyper import config, hyper, typed
from possjax.networks import q_network
from possjax.rules import Choice, Real

ACTION_SELECTIONS = ("disagreement", "mean")


@config
class MVEnsembleConfig(ensemble.EnsembleKeys):
    """Possibilistic ensemble of mean–variance networks (thesis Ch. 8 future work; possjax/agents/mv_ensemble.py).
    Ensemble keys (size, possibility_update, alpha, max_grad_norm) as ensemble's, the network as dqn's."""

    name: ClassVar[str] = "mv_ensemble"
    target: str = hyper("independent", Choice(ensemble.TARGETS),
                        doc="independent: each member its own MV-PDQN target; conservative: μ_tgt = r + γ min_j "
                            "μ_j⁻(s', a'), a' = argmax min_j μ_j⁻")
    conservative_target: str = hyper("max_min", Choice(("max_min",), "min_max is the thesis code's ensemble target; "
                                                                     "mv_ensemble's conservative target is max_min "
                                                                     "only"),
                                     doc="target=conservative: max_min, max_a' min_j μ_j⁻(s',a') (the only one here)")
    action_selection: str = hyper("disagreement", Choice(ACTION_SELECTIONS),
                                  doc="disagreement: argmax_a m + κ d (p-weighted mean and spread of the members' μ); "
                                      "mean: argmax_a m")
    loss: str = hyper("kl", Choice(pdqn.LOSSES), doc="MV-PDQN loss of each member: kl (thesis) or w2")
    var_floor: float = pdqn.var_floor_field()
    kappa: float = hyper(1.0, Real(), traced=True,
                         doc="weight κ of the members' disagreement d (epistemic) in the action rule; negative "
                             "values (pessimism) are meaningful")
    variance_scaling: str = pseudo_counts.variance_scaling_field()
    count_bits: int = pseudo_counts.count_bits_field()


CONFIGS = {"mv_ensemble": MVEnsembleConfig}

# The numeric keys some code path never reads, and the choices that read them (possjax.agents.base):
# the ensemble's; κ of the disagreement rule (`action_scores`); var_floor, the floor of σ²_tgt, which
# the members' loss reads unless it ignores σ²_tgt (mse_var, nll) and the likelihood ℓ_i reads unless
# possibility_update=none leaves the weights alone.
READ_ONLY_WITH = {
    **ensemble.READ_ONLY_WITH,
    "kappa": {"action_selection": ("disagreement",)},
    "var_floor": {"loss": ("kl", "w2"), "possibility_update": ("bayes", "ema", "avg_likelihood_ema")},
}


class MVEnsembleState(NamedTuple):
    params: dict  # flax params of the MV network, every leaf [N, ...]
    target_params: dict
    opt_state: optax.OptState
    log_p: jax.Array  # [N] log possibility weights, max 0
    counts: jax.Array | None  # [2^count_bits, A] pseudo-counts with variance_scaling=count, else None
    resampling: ensemble.Resampling | None  # with resample_below set, else None
    rows: lazy_rows.RowClock | None = None  # with lazy_rows, else None


def check(spec, cfg) -> None:
    cfg = typed(CONFIGS, cfg)
    ensemble.check(spec, cfg)


# ------------------------------------------------------------------ pure pieces


def consistency_loss(mu, var, mu_tgt, var_tgt):
    """-log sup_q min(f(q; μ, σ²), f(q; μ_tgt, σ²_tgt)) = (μ - μ_tgt)² / 2(σ + σ_tgt)² for Gaussian possibilities."""
    return jnp.square(mu - mu_tgt) / (2.0 * jnp.square(jnp.sqrt(var) + jnp.sqrt(var_tgt)))


def member_targets(next_mu, next_log_var, reward, terminated, gamma: float, var_floor: float, target: str,
                   var_scale=None):
    """(μ_tgt, σ²_tgt), each [B, N] ([B, 1] for a conservative μ_tgt), from target heads [B, N, A].

    `var_scale` [B] (None: 1) multiplies σ²_tgt before the floor (`variance_scaling=count`)."""
    if target == "conservative":
        pessimistic = next_mu.min(axis=-2)  # [B, A]: min_j μ_j⁻(s', ·)
        action = jnp.argmax(pessimistic, axis=-1)[:, None]  # [B, 1], shared by the members
        next_value = pdqn.take(pessimistic[:, None, :], action)
    else:  # independent
        action = jnp.argmax(next_mu, axis=-1)  # [B, N]
        next_value = pdqn.take(next_mu, action)
    return pdqn.mv_target(next_value, pdqn.take(next_log_var, action), reward[:, None], terminated[:, None],
                          gamma, var_floor, None if var_scale is None else var_scale[:, None])


def weighted_spread(mu, p):
    """p-weighted mean m and spread d of member means mu [..., N, A] under weights p [N]: each [..., A]."""
    w = (p / p.sum())[:, None]
    m = jnp.sum(w * mu, axis=-2)
    d = jnp.sqrt(jnp.sum(w * jnp.square(mu - m[..., None, :]), axis=-2))
    return m, d


def action_scores(mu, p, rule: str, kappa: float):
    """Q̄(s, a) of every action from member means mu [N, A] and weights p [N] (see the module docstring)."""
    m, d = weighted_spread(mu, p)
    return m + kappa * d if rule == "disagreement" else m  # mean: κ = 0


# ------------------------------------------------------------------------ agent


def make(spec, cfg) -> Agent:
    cfg = typed(CONFIGS, cfg)
    num_actions = spec.num_actions
    net = q_network(cfg, 2 * num_actions, spec)
    optimiser_init, optimiser_update = ensemble.member_optimiser(optim.adam(cfg), cfg)
    size = int(cfg.size)
    gamma, tau, epsilon = cfg.gamma, cfg.tau, cfg.epsilon
    var_floor, loss_fn_of = cfg.var_floor, pdqn.LOSS_FNS[cfg.loss]
    target_rule, possibility_rule, alpha = cfg.target, cfg.possibility_update, cfg.alpha
    action_rule, kappa = cfg.action_selection, cfg.kappa
    scaler = pseudo_counts.batch_scaler(spec, cfg)
    resample = ensemble.resampler(cfg, size)
    rows = lazy_rows.of(spec, cfg)

    def heads(params, x):
        return pdqn.split_heads(ensemble.ensemble_q(net, params, x), num_actions)  # each [..., N, A]

    def init(key):
        params = ensemble.init_members(net, spec, key, size)
        return MVEnsembleState(params, params, optimiser_init(params), jnp.zeros((size,), jnp.float32),
                               None if scaler is None else scaler[0], None if resample is None else resample[0],
                               rows.init())

    def act(state, obs, key, explore):
        mu, _ = heads(state.params, obs)
        greedy = jnp.argmax(action_scores(mu, jnp.exp(state.log_p), action_rule, kappa)).astype(jnp.int32)
        return dqn.epsilon_greedy(key, greedy, num_actions, epsilon) if explore else greedy

    def update(state, batch: Transition, key):
        next_mu, next_log_var = heads(rows.target(state, batch, tau), batch.next_obs)  # [B, N, A]
        counts, var_scale = state.counts, None
        if scaler is not None:
            counts, var_scale = scaler[1](state.counts, batch.obs, batch.action)
        mu_tgt, var_tgt = member_targets(next_mu, next_log_var, batch.reward, batch.terminated, gamma, var_floor,
                                         target_rule, var_scale)
        taken = batch.action[:, None]  # [B, 1]: the same action for every member

        def loss_fn(params):
            mu, log_var = heads(params, batch.obs)
            mu_a, log_var_a = pdqn.take(mu, taken), pdqn.take(log_var, taken)  # [B, N]
            losses = jnp.mean(loss_fn_of(mu_a, jnp.exp(log_var_a), mu_tgt, var_tgt), axis=0)  # [N]
            # Members' params are disjoint, so the gradient of the sum is each member's own gradient.
            return losses.sum(), (losses, mu, mu_a, log_var_a)

        (_, (losses, mu, mu_a, log_var_a)), grads = rows.value_and_grad(loss_fn, state.params, batch.obs)
        # Likelihood of the targets before the gradient step, as in Algorithm 2.
        neg_log_lik = jnp.mean(consistency_loss(mu_a, jnp.exp(log_var_a), mu_tgt, var_tgt), axis=0)  # [N]
        new, metrics = ensemble.learn(state._replace(counts=counts), grads, optimiser_update, tau, neg_log_lik,
                                      possibility_rule, alpha, resample, key, rows,
                                      **ensemble.weight_options(cfg))
        metrics.update({
            "loss": losses.mean(),
            "q_mean": mu_a.mean(),
            "log_var_mean": log_var_a.mean(),
            "disagreement": weighted_spread(mu, jnp.exp(state.log_p))[1].mean(),  # epistemic: d, batch and actions
            "aleatoric": jnp.exp(0.5 * log_var_a).mean(),  # σ_i(s, a) of the taken actions
        })
        return new, metrics

    return Agent(init=init, act=act, update=update)
