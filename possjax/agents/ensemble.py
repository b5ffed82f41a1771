"""Possibilistic Q-ensembles (thesis Chapter 4, Algorithm 2).

N Q-networks (`size`), each with its own initialisation, target network and Adam
state, all trained on one common minibatch per update, and a possibility weight
p_i per member (max_i p_i = 1; ignorance p = 1 at the start).

Members are ONE stacked pytree: the flax MLP params of `possjax.networks.mlp`
with a leading member axis [N, ...], so member i is `tree.map(lambda x: x[i])`.
The forward and backward passes are one `vmap` of the flax network over that
axis, never a loop over members. One plain vmap rather than a block-diagonal
wide matmul over all members or a hand-laid-out member-batched layout: in
training on a 2-core CPU it ran about 25% faster than the block-diagonal form and
as fast as the hand-batched one, and it is the simplest of the three.

Options (`EnsembleConfig`, from which `possjax/conf/algo/ensemble.yaml` is generated):

* `target`: `independent`, y_i = r + γ max_a' Q_i⁻(s', a') (4.1.1), or
  `conservative`, y = r + γ max_a' min_j Q_j⁻(s', a') shared by all (4.1.2);
  `conservative_target: min_max` swaps the two, r + γ min_j max_a' Q_j⁻(s', a'),
  as the thesis's code computes it (`use_ensemble_min`).
* `possibility_update`, from the batch losses L_i = mean_B (y_i - Q_i(s, a))²
  before the gradient step (Algorithm 2 lines 12-15), with ℓ_i = exp(-L_i):
  `bayes`, p_i ← p_i ℓ_i / max_j p_j ℓ_j; `ema`, p_i ← max(α p_i_old, bayes)
  (4.2); `none`, p = 1 always; `avg_likelihood_ema`, the code's unused option,
  p_i ← clip((1 - α) p_i + α ℓ_i / mean_j ℓ_j, 0.1, 1). Weights are kept as logs
  (`log_p`), so losses of order 1e4 neither underflow to 0/0 nor give NaN.
  The code's variants (`update_log_possibility`): `ema_prior: false` drops the
  prior from the EMA's second term, min(max(α p_i, ℓ_i / max_j p_j ℓ_j), 1);
  `weight_floor` floors every weight after each update (the code: 0.001);
  `weight_normalisation: sum` divides the weights by their sum, not their max.
* `action_selection`: `mev`, argmax_a max_i p_i Q_i(s, a) (4.3.1), or `vote`,
  each member votes argmax_a Q_i(s, a) with weight p_i and the action with the
  largest total wins, ties going to the lowest action index (4.3.2). ε-greedy
  (`epsilon`) on top of either when exploring.
* `resample_below` θ (null: off), `resample_patience`, `resample_noise`: a member
  whose possibility stays below θ for `resample_patience` consecutive updates is
  replaced by the most possible member plus noise, with its weight reset to 1
  (`resample_members` says why); `resamples` and `members_alive` are logged.
* Bootstrapped DQN with randomized prior functions (Osband et al. 2016, 2018), as three options:
  `prior_scale` β (null: off): member i's Q-values are f_i(s) + β g_i(s), g_i a network of the same shape
  that is initialised once and never trained, shared by the member and its target;
  `mask_prob` (null: off): each stored transition carries a Bernoulli(mask_prob) mask per member, and member
  i's loss is mean_B(m_i (y_i - Q_i)²), its bootstrap sample of the replay;
  `action_selection: thompson`: one member acts greedily for a whole episode, drawn at each episode's start
  with probability p_i / Σ_j p_j (uniform without a possibility update: Bootstrapped DQN's own rule).
  `algo=boot_dqn` is this agent with bsuite's baseline settings (`BootDQNConfig`).

An ensemble of size 1 with `possibility_update=none`, `action_selection=mev`
is DQN: its member is initialised from the agent key itself, exactly as `dqn`
initialises its network (bit for bit), it takes the same actions, and its
parameter updates agree with dqn's to float rounding (tests/test_ensemble.py).
"""

from __future__ import annotations

from typing import ClassVar, NamedTuple

import jax
import jax.numpy as jnp
import optax

from possjax import lazy_rows, optim
from possjax import possibility as poss
from possjax.agents import dqn
from possjax.agents.base import SET, Agent
from possjax.types import ConfigError, Transition
from possjax.hyper import config, hyper, hyper_default, typed
from possjax.networks import q_network
from possjax.rules import OPTIONAL_RATE, POSITIVE, Choice, Flag, Real

TARGETS = ("independent", "conservative")
POSSIBILITY_UPDATES = ("bayes", "ema", "none", "avg_likelihood_ema")
CONSERVATIVE_TARGETS = ("max_min", "min_max")
NORMALISATIONS = ("max", "sum")
AVG_EMA_FLOOR = 0.1  # avg_likelihood_ema keeps every weight >= 0.1 (the code's constant)
ACTION_SELECTIONS = ("mev", "vote", "thompson")
# Folded into the agent key for the prior networks and for the first acting member: the members' keys stay as
# they were.
PRIOR_KEY = 0x7072
THOMPSON_KEY = PRIOR_KEY + 1


@config
class EnsembleKeys(dqn.DQNConfig):
    """The keys of a possibilistic ensemble, shared with mv_ensemble. Network, optimiser and schedule as dqn's."""

    max_grad_norm: float | None = hyper(None, OPTIONAL_RATE, traced=True,
                                        doc="clip each member's gradient norm before Adam (null: no clipping)")
    size: int = hyper(5, POSITIVE, doc="ensemble members N, each with its own init, target network and Adam state")
    target: str = hyper("conservative", Choice(TARGETS),
                        doc="independent: y_i = r + γ max_a' Q_i⁻(s',a') (4.1.1); conservative: r + γ max_a' "
                            "min_j Q_j⁻(s',a') (4.1.2)")
    possibility_update: str = hyper("ema", Choice(POSSIBILITY_UPDATES),
                                    doc="bayes: p_i ← p_i ℓ_i / max_j p_j ℓ_j, ℓ_i = exp(-L_i); ema: max(α p_i_old, "
                                        "bayes) (4.2); none: p = 1; avg_likelihood_ema: clip((1-α) p_i + α ℓ_i / "
                                        "mean_j ℓ_j, 0.1, 1) (the thesis code's unused option)")
    conservative_target: str = hyper("max_min", Choice(CONSERVATIVE_TARGETS),
                                     doc="target=conservative: max_min, max_a' min_j Q_j⁻(s',a') (4.1.2); min_max, "
                                         "min_j max_a' Q_j⁻(s',a') (the thesis code)")
    ema_prior: bool = hyper(True, Flag(), doc="possibility_update=ema: true, max(α p_i_old, p_i ℓ_i / max_j p_j ℓ_j) "
                                              "(4.2); false, min(max(α p_i_old, ℓ_i / max_j p_j ℓ_j), 1), the prior "
                                              "dropped (the thesis code)")
    weight_floor: float = hyper(0.0, Real(0.0, 1.0, high_open=True), traced=True,
                                doc="every weight is raised to at least this after each update (the thesis code: "
                                    "0.001); 0: no floor (1 would pin every weight at 1)")
    weight_normalisation: str = hyper("max", Choice(NORMALISATIONS),
                                      doc="after each update the weights are divided by their max (max p = 1, Ch. 4) "
                                          "or by their sum (sum; the thesis code's normalise option)")
    alpha: float = hyper(0.9, Real(0.0, 1.0, high_open=True), traced=True,
                         doc="EMA floor: no weight falls by more than a factor α per update (1 would freeze them)")
    action_selection: str = hyper("mev", Choice(ACTION_SELECTIONS),
                                  doc="mev: argmax_a max_i p_i Q_i(s,a) (4.3.1); vote: p-weighted majority vote "
                                      "(4.3.2); thompson: one member, drawn ∝ p_i each episode, acts greedily")
    resample_below: float | None = hyper(None, Real(0.0, 1.0, low_open=True, nullable=True), traced=True,
                                         doc="θ: a member whose possibility stays below θ ...")
    resample_patience: int = hyper(100, POSITIVE, traced=True,
                                   doc="... for this many consecutive updates is replaced by the best member + "
                                       "noise, weight reset to 1 (null θ: off)")
    resample_noise: float = hyper(0.01, Real(0.0), traced=True,
                                  doc="std of that noise, relative to each parameter array's RMS (0: an exact copy)")


@config
class EnsembleConfig(EnsembleKeys):
    """Possibilistic Q-ensembles (thesis Chapter 4, Algorithm 2). Network, optimiser and schedule as dqn's."""

    name: ClassVar[str] = "ensemble"
    prior_scale: float | None = hyper(None, Real(0.0, nullable=True), traced=True,
                                      doc="β: Q_i = f_i + β g_i, g_i a fixed random network per member (randomized "
                                          "prior functions); null: no prior network")
    mask_prob: float | None = hyper(None, Real(0.0, 1.0, low_open=True, nullable=True), traced=True,
                                    doc="bootstrap masks: each transition trains member i with this probability "
                                        "(drawn when stored); null: every member trains on every transition")


@config
class BootDQNConfig(EnsembleConfig):
    """Bootstrapped DQN with randomized prior functions: the ensemble agent with bsuite 0.3.6's `boot_dqn`
    baseline settings (its JAX `boot_dqn` agent, `default_agent`): 20 members, prior scale 5,
    two hidden layers of 50, Adam 1e-3, batches of 128, an update every env step from 128 transitions on, a
    replay of 10,000, γ 0.99, no ε, mask probability 1 (so no masks), a new acting member each episode.
    bsuite copies each target every 4 updates; here the target follows by Polyak averaging at τ = 1/4 per
    update (the lazy-rows path, possjax/lazy_rows.py, follows a constant rate exactly)."""

    name: ClassVar[str] = "boot_dqn"
    hidden: int = hyper_default(EnsembleConfig, "hidden", 50)
    layers: int = hyper_default(EnsembleConfig, "layers", 2)
    batch_size: int = hyper_default(EnsembleConfig, "batch_size", 128)
    epsilon: float = hyper_default(EnsembleConfig, "epsilon", 0.0)
    tau: float = hyper_default(EnsembleConfig, "tau", 0.25)
    train_every: int = hyper_default(EnsembleConfig, "train_every", 1)
    learning_starts: int = hyper_default(EnsembleConfig, "learning_starts", 128)
    buffer_size: int = hyper_default(EnsembleConfig, "buffer_size", 10000)
    size: int = hyper_default(EnsembleConfig, "size", 20)
    target: str = hyper_default(EnsembleConfig, "target", "independent")
    possibility_update: str = hyper_default(EnsembleConfig, "possibility_update", "none")
    action_selection: str = hyper_default(EnsembleConfig, "action_selection", "thompson")
    prior_scale: float | None = hyper_default(EnsembleConfig, "prior_scale", 5.0)


CONFIGS = {"ensemble": EnsembleConfig, "boot_dqn": BootDQNConfig}

# The numeric keys some code path never reads, and the choices that read them (possjax.agents.base):
# α is the EMA of those two weight rules (`update_log_possibility`); the patience and the noise exist
# only with resampling on (`resampler`).
READ_ONLY_WITH = {
    "alpha": {"possibility_update": ("ema", "avg_likelihood_ema")},
    "resample_patience": {"resample_below": (SET,)},
    "resample_noise": {"resample_below": (SET,)},
}

# log p never goes below this (finite, so the loop's NaN/inf check stays quiet);
# exp of anything under about -104 is already 0 in float32.
LOG_P_MIN = -float(jnp.finfo(jnp.float32).max)


class Resampling(NamedTuple):
    """Bookkeeping of `resample_below` (see `resample_members`)."""

    below: jax.Array  # [N] int32: consecutive updates each member's possibility has been below θ
    count: jax.Array  # () int32: members re-initialised so far


class Thompson(NamedTuple):
    """Which member acts this episode (`action_selection=thompson`)."""

    member: jax.Array  # () int32


class EnsembleState(NamedTuple):
    params: dict  # flax params, every leaf [N, ...]
    target_params: dict  # same shape
    opt_state: optax.OptState  # Adam moments per member (leading axis N); see `make`
    log_p: jax.Array  # [N] log possibility weights, max 0
    resampling: Resampling | None = None  # with resample_below set, else None (the state as it always was)
    rows: lazy_rows.RowClock | None = None  # with lazy_rows, else None
    prior: dict | None = None  # with prior_scale set: the prior networks' params, leaves [N, ...], never trained
    acting: Thompson | None = None  # with action_selection=thompson, else None


def check(spec, cfg) -> None:
    cfg = typed(CONFIGS, cfg)
    dqn.check(spec, cfg)
    if cfg.lazy_rows and cfg.resample_below is not None:
        # A resampled member is a noisy copy of another, target included, which the lazily stored target rows
        # (possjax.lazy_rows) cannot express.
        raise ConfigError("algo.resample_below copies members whole, which algo.lazy_rows=true cannot follow; "
                          "set one of them off (algo.resample_below=null or algo.lazy_rows=false).")


# ------------------------------------------------------------------ pure pieces


def member_keys(key: jax.Array, size: int) -> jax.Array:
    """Init keys of the members: `size` splits of `key`, or `key` itself for a single member (as dqn)."""
    return key[None] if size == 1 else jax.random.split(key, size)


def init_members(net, spec, key: jax.Array, size: int) -> dict:
    """Stacked params [N, ...] of `size` members of `net`, each from its own key (`member_keys`)."""
    return jax.vmap(lambda k: net.init(k, jnp.zeros(spec.obs_shape, jnp.float32)))(member_keys(key, size))


def member_optimiser(optimiser, cfg):
    """(init, update) of one optimiser per member over the stacked params.

    Adam is elementwise, so one Adam over the stacked tree IS one Adam per member (their step counts
    agree, all members step together); only per-member gradient clipping needs a vmap over members.
    (The unvmapped form is also the one that matches dqn bit for bit at size 1.)
    """
    if cfg.max_grad_norm is not None:
        return jax.vmap(optimiser.init), jax.vmap(optimiser.update)
    return optimiser.init, optimiser.update


def ensemble_q(net, params: dict, x: jax.Array) -> jax.Array:
    """Q-values of every member, [..., N, A], for observations x [..., obs] shared by all members."""
    return jax.vmap(net.apply, in_axes=(0, None), out_axes=-2)(params, x)


def ensemble_target(next_q: jax.Array, reward, terminated, gamma: float, target: str,
                    order: str = "max_min") -> jax.Array:
    """TD targets [B, N] (independent) or [B, 1] (conservative) from target-network values next_q [B, N, A].

    `order` (conservative only): "max_min", max_a' min_j Q_j⁻(s', a') (4.1.2); "min_max", min_j max_a' Q_j⁻(s', a'),
    the thesis code's (`td_loss_ensemble` with use_ensemble_min). min_max >= max_min always.
    """
    if target == "independent":  # y_i = r + γ max_a' Q_i⁻(s', a')
        next_value = next_q.max(axis=-1)
    elif target == "conservative" and order == "min_max":  # y = r + γ min_j max_a' Q_j⁻(s', a')
        next_value = next_q.max(axis=-1).min(axis=-1, keepdims=True)
    else:  # conservative: y = r + γ max_a' min_j Q_j⁻(s', a')
        next_value = next_q.min(axis=-2).max(axis=-1, keepdims=True)
    return dqn.td_target(reward[:, None], terminated[:, None], next_value, gamma)


def update_log_possibility(log_p: jax.Array, losses: jax.Array, rule: str, alpha: float, ema_prior: bool = True,
                           floor: float = 0.0, normalisation: str = "max") -> jax.Array:
    """New log weights [N] from the members' batch losses L_i (likelihood ℓ_i = exp(-L_i)).

    The rule's weights are divided by their max, floored at `floor` (0: no floor), and with
    `normalisation="sum"` divided by their sum: the thesis code's order (`td_loss_ensemble`). With the
    defaults (ema_prior, no floor, max) the max stays exactly 0 and the division by the max is exact.
    """
    if rule == "none":
        new = jnp.zeros_like(log_p)
    elif rule == "avg_likelihood_ema":  # clip((1 - α) p + α ℓ_i / mean_j ℓ_j, 0.1, 1)
        log_ratio = -losses - (jax.nn.logsumexp(-losses) - jnp.log(losses.shape[-1]))  # log ℓ_i / mean ℓ, finite
        new = jnp.log(jnp.clip((1.0 - alpha) * jnp.exp(log_p) + alpha * jnp.exp(log_ratio), AVG_EMA_FLOOR, 1.0))
    elif rule == "ema" and not ema_prior:
        # the code's EMA: min(max(α p_i, ℓ_i / max_j p_j ℓ_j), 1), the prior p_i dropped from the second term
        likelihood = -losses - jnp.max(log_p - losses)  # log ℓ_i / max_j p_j ℓ_j: ≥ 0 for the arg max
        new = jnp.minimum(poss.ema_floor_log(log_p, likelihood, alpha), 0.0)
    else:
        new = poss.possibilistic_bayes_log(log_p, losses)  # log(p_i ℓ_i / max_j p_j ℓ_j)
        if rule == "ema":
            # Section 4.2 (prose): max(α p'_i, p_i ℓ_i / max_j p_j ℓ_j), floored against the OLD weight p'_i,
            # so no weight falls by more than a factor α per update. Algorithm 2 line 15 instead writes
            # `p ← p ℓ / max; p ← max(α p, p)`, a no-op that is plain `bayes`; we follow the prose.
            new = poss.ema_floor_log(log_p, new, alpha)
    new = poss.sup_normalise_log(jnp.maximum(new, LOG_P_MIN))
    new = jnp.maximum(new, jnp.log(floor))  # floor 0: log 0 = -inf, no floor (no `if`: a sweep's floor is traced)
    if normalisation == "sum":
        new = new - jax.nn.logsumexp(new)
    return new


def weight_options(cfg) -> dict:
    """The keyword options of `update_log_possibility` an algo config sets."""
    return {"ema_prior": bool(cfg.ema_prior), "floor": cfg.weight_floor,
            "normalisation": cfg.weight_normalisation}


def resample_members(key, members: dict, log_p, state: Resampling, below: float, patience: int, noise: float):
    """Re-initialise the members whose possibility has stayed below θ = `below` for `patience` updates.

    `members` holds member-stacked pytrees (leaves [N, ...]): "params", "target_params", and "opt_state"
    (its leaves with a member axis). A resampled member i becomes the most possible member's copy plus
    Gaussian noise of `noise` times each leaf's RMS (params and target params alike), takes over that
    member's optimiser moments, and gets its weight reset to 1 (ignorance); the others are untouched.

    Why best + noise rather than fresh parameters: the weights are a posterior over members, and
    weight degeneracy (all but one member impossible) is what a particle filter fixes by resampling
    from the plausible particles with jitter. A fresh initialisation has TD errors of the size of the
    returns, so its possibility exp(-L) collapses within a few updates and it is resampled again: it
    costs the same compute and adds no plausible hypothesis. A perturbed copy of the best member starts
    plausible, and its noise restores the disagreement the action rules and targets feed on.

    Returns (members, log_p, Resampling, fired [N] bool). Both outcomes are computed every update (no
    cond on a vmapped predicate: it would run both branches anyway, see docs/architecture.md), so resampling
    costs one noise draw per parameter.
    """
    count_below = jnp.where(jnp.exp(log_p) < below, state.below + 1, 0)
    fired = count_below >= patience
    best = jnp.argmax(log_p)

    def pick(x, y):  # member i: y[i] where fired, else x[i]
        return jnp.where(fired.reshape(-1, *([1] * (x.ndim - 1))), y, x)

    leaves, treedef = jax.tree.flatten(members["params"])
    keys = jax.random.split(key, len(leaves))
    copies = [x[best] + noise * jnp.sqrt(jnp.mean(jnp.square(x[best]))) * jax.random.normal(k, x.shape, x.dtype)
              for x, k in zip(leaves, keys)]
    fresh = jax.tree.unflatten(treedef, copies)
    out = {
        "params": jax.tree.map(pick, members["params"], fresh),
        "target_params": jax.tree.map(pick, members["target_params"], fresh),
        "opt_state": jax.tree.map(lambda x: pick(x, x[best][None]) if x.ndim else x, members["opt_state"]),
    }
    return (out, jnp.where(fired, 0.0, log_p),
            Resampling(jnp.where(fired, 0, count_below), state.count + fired.sum(dtype=jnp.int32)), fired)


def resampler(cfg, size: int):
    """For `resample_below=θ`: (initial Resampling, step); None when resample_below is null.

    step(key, state, log_p) -> (state with members replaced, log_p, metrics): metrics are "resamples" (so
    far) and "members_alive" (members with p ≥ θ after the update: what an actual shrink would keep).
    Works on any state with params / target_params / opt_state / resampling fields.
    """
    if cfg.resample_below is None:
        return None
    below, patience, noise = cfg.resample_below, cfg.resample_patience, cfg.resample_noise

    def step(key, state, log_p):
        members = {"params": state.params, "target_params": state.target_params, "opt_state": state.opt_state}
        members, log_p, resampling, _ = resample_members(key, members, log_p, state.resampling, below, patience,
                                                         noise)
        metrics = {"resamples": resampling.count.astype(jnp.float32),
                   "members_alive": jnp.sum(jnp.exp(log_p) >= below).astype(jnp.float32)}
        return state._replace(resampling=resampling, **members), log_p, metrics

    return Resampling(jnp.zeros((size,), jnp.int32), jnp.zeros((), jnp.int32)), step


def learn(state, grads, optimiser_update, tau: float, neg_log_lik, rule: str, alpha: float, resample, key,
          rows=lazy_rows.DENSE, **weights):
    """The end of every ensemble update, on a state with params / target_params / opt_state / log_p fields.

    One optimiser step of every member and the Polyak target update (`rows`: the `possjax.lazy_rows` path), the
    possibility update from the members' negative log-likelihoods L_i (taken before the step, as in Algorithm 2;
    `weights`: the options of `update_log_possibility`, see `weight_options`), then resampling (`resampler`, or
    None).
    Returns (state, metrics: "weight", "weight_mean" and the resampling ones).
    """
    state, metrics = rows.learn(optimiser_update, state, grads, tau), {}
    log_p = update_log_possibility(state.log_p, neg_log_lik, rule, alpha, **weights)
    if resample is not None:
        state, log_p, metrics = resample[1](key, state, log_p)
    weight = jnp.exp(log_p)
    return state._replace(log_p=log_p), {"weight": weight, "weight_mean": weight.mean(), **metrics}


def greedy_action(q: jax.Array, p: jax.Array, rule: str) -> jax.Array:
    """The ensemble's greedy action from member Q-values q [N, A] and weights p [N]."""
    # mev is the thesis' formula as written: with negative Q-values an almost impossible member
    # (p_i ≈ 0) scores ≈ 0, above the others; CartPole's Q-values are positive.
    if rule == "mev":  # argmax_a max_i p_i Q_i(s, a) (4.3.1)
        return jnp.argmax(jnp.max(p[:, None] * q, axis=0)).astype(jnp.int32)
    # vote: p-weighted majority vote of the members' greedy actions (4.3.2)
    votes = jax.nn.one_hot(jnp.argmax(q, axis=-1), q.shape[-1], dtype=p.dtype)  # [N, A]
    return jnp.argmax(p @ votes).astype(jnp.int32)  # a tie goes to the lowest action index


# ------------------------------------------------------------------------ agent


def make(spec, cfg) -> Agent:
    cfg = typed(CONFIGS, cfg)
    net = q_network(cfg, spec.num_actions, spec)
    optimiser = optim.adam(cfg)
    size = int(cfg.size)
    gamma, tau, epsilon = cfg.gamma, cfg.tau, cfg.epsilon
    target_rule, possibility_rule = cfg.target, cfg.possibility_update
    action_rule, alpha = cfg.action_selection, cfg.alpha
    order, weights = cfg.conservative_target, weight_options(cfg)
    prior_scale, mask_prob = cfg.prior_scale, cfg.mask_prob
    thompson = action_rule == "thompson"

    optimiser_init, optimiser_update = member_optimiser(optimiser, cfg)
    resample = resampler(cfg, size)
    rows = lazy_rows.of(spec, cfg)

    def q_values(state, params, x):
        """[..., N, A]: the members' networks `params`, plus β times their prior networks with priors on."""
        q = ensemble_q(net, params, x)
        return q if prior_scale is None else q + prior_scale * ensemble_q(net, state.prior, x)

    def draw_member(log_p, key):
        return Thompson(jax.random.categorical(key, log_p).astype(jnp.int32))

    def init(key):
        params = init_members(net, spec, key, size)
        log_p = jnp.zeros((size,), jnp.float32)
        prior = None if prior_scale is None else init_members(net, spec, jax.random.fold_in(key, PRIOR_KEY), size)
        acting = draw_member(log_p, jax.random.fold_in(key, THOMPSON_KEY)) if thompson else None
        return EnsembleState(params, params, optimiser_init(params), log_p,
                             None if resample is None else resample[0], rows.init(), prior, acting)

    def act(state, obs, key, explore):
        q = q_values(state, state.params, obs)
        if thompson:
            greedy = jnp.argmax(q[state.acting.member]).astype(jnp.int32)
        else:
            greedy = greedy_action(q, jnp.exp(state.log_p), action_rule)
        return dqn.epsilon_greedy(key, greedy, spec.num_actions, epsilon) if explore else greedy

    def update(state, batch: Transition, key):
        next_q = q_values(state, rows.target(state, batch, tau), batch.next_obs)  # [B, N, A]
        target = jax.lax.stop_gradient(ensemble_target(next_q, batch.reward, batch.terminated, gamma, target_rule,
                                                       order))

        def loss_fn(params):
            q = q_values(state, params, batch.obs)  # [B, N, A]
            q_taken = jnp.take_along_axis(q, batch.action[:, None, None].astype(jnp.int32), axis=-1)[..., 0]
            squared = (q_taken - target) ** 2  # [B, N]
            # L_i; with masks, over member i's bootstrap sample (bsuite's form: the mean over the whole batch).
            losses = jnp.mean(squared if mask_prob is None else batch.mask * squared, axis=0)
            # Members' params are disjoint, so the gradient of the sum is each member's own ∇L_i.
            return losses.sum(), (losses, q, q_taken)

        (_, (losses, q, q_taken)), grads = rows.value_and_grad(loss_fn, state.params, batch.obs)
        state, metrics = learn(state, grads, optimiser_update, tau, losses, possibility_rule, alpha, resample, key,
                               rows, **weights)
        metrics.update({
            "loss": losses.mean(),
            "q_mean": q_taken.mean(),
            "disagreement": q.std(axis=1).mean(),  # std across members of Q(s, a), mean over batch and actions
        })
        return state, metrics

    # A new acting member at the start of each episode, drawn ∝ p (uniform when p = 1).
    new_episode = (lambda state, key: state._replace(acting=draw_member(state.log_p, key))) if thompson else None
    replay_mask = None if mask_prob is None else (lambda key: jax.random.bernoulli(key, mask_prob, (size,)))
    return Agent(init=init, act=act, update=update, new_episode=new_episode, replay_mask=replay_mask)
