"""Possibilistic model-based actor-critic: zero-step (Algorithm 3) and one-step (Algorithm 4).

Both run DDPG's real-transition update (`possjax.agents.ddpg`, reused, not
copied) and, in the same `update`, train

- a reward model g(s, a, s') by MSE against the observed reward, and
- a state model of P(s' | s, a), `state_model`:
  * `gaussian` (Section 5.3.2): one network gives μ(s, a) and log σ(s, a) (diagonal),
    trained by the NLL  Σ_d log σ_d + (s'_d - μ_d)² / (2σ_d²); samples μ + σ ε;
  * `quantile` (Section 5.3.1): two networks (one parameter set each, stacked and
    vmapped) give the τ and 1-τ quantiles (τ = `quantile_tau`, 0.1: the thesis's
    bounds 0.1 and 0.9), each trained by the pinball loss; samples are uniform
    between them, q_τ + (q_{1-τ} - q_τ) u, u ~ U(0, 1)^d: every state in the
    box is fully possible.

Every `plan_every` env steps the loop calls `plan`, one critic step on imagined
optimistic targets, then one actor step and the Polyak update (Algorithm 3 lines
40-42, Algorithm 4 lines 38-40):

- `zerostep` (Section 5.1): K = `neighbours` states s*_k drawn uniformly from the
  ε-ball (ε = `radius`, Euclidean) around each sampled s, a*_k = μ_φ(s*_k), n =
  `samples` successors s'_{k,i} ~ P(·|s*_k, a*_k), y_{k,i} = g(s*_k, a*_k, s'_{k,i}) +
  γ Q⁻(s'_{k,i}, μ(s'_{k,i})), y_k = max_i y_{k,i}, loss (1/K) Σ_k (Q(s*_k, a*_k) - y_k)².
  PROSE OVER PSEUDO-CODE: Algorithm 3 line 36 regresses Q_θ(s_j, a_j), the real
  pair, onto the neighbour targets; Section 5.1 regresses Q_θ(s*_k, a*_k), the
  neighbour pair the target was imagined from. We follow the prose
  (`zerostep_q_at: neighbour`); `zerostep_q_at: real` is the pseudo-code's reading.
- `onestep` (Section 5.2): n successors S_i ~ P(·|s', μ(s')), R_i = g(s', μ(s'), S_i),
  y_i = r + γ R_i + γ² Q⁻(S_i, μ(S_i)), y = max_i y_i, loss (Q(s, a) - y)². A real
  transition that TERMINATED has no continuation, so its target is r
  (y = r + γ (1 - terminated) [R + γ Q⁻]); truncated ones bootstrap as usual.

Targets use the target critic Q⁻ (Algorithms 3-4; the prose writes Q_θ) and the
actor DDPG bootstraps with (`target_actor`, see ddpg.py). Neither model predicts
termination, so imagined transitions never terminate (as in the thesis), unless
`imagined_termination: true` (off by default; MuJoCo envs only): an imagined
successor that the env's own termination test on observations (its spec's
`termination_on_obs`), calls terminal gets no bootstrap, Q⁻(S) -> 0, as a real
terminal transition gets none.

On Hopper the method loses seeds to its optimistic targets; what `diagnose`'s metrics show and what
`imagined_termination` changes: docs/guides/hopper-collapse.md.

`predict_delta: true` (default) parameterises the state model's location as
s + net(s, a) (for quantiles: both bounds), a reparameterisation of the same
model class that is much easier to fit than s' itself; `false` is the literal one.

The thesis's code (`loss_func.py`, ActorCriticLossMaxMaxFix_*) runs differently;
each difference is an option (protocol=thesis_code sets them; docs/guides/thesis-code.md):

- `plan_probability: p` (null: off): no separate planning update; each update
  regresses on the imagined targets instead of the real ones with probability p
  (the code's rl_p), else on r + γ Q⁻(s', μ⁻(s')). Under vmap one coin per seed
  selects between both targets, so the imagined ones are computed every update.
- `reward_inputs: ss`: the reward model is R(s, s') (the code's RewardModel), not g(s, a, s').
- `neighbourhood: cube`: neighbours uniform in s + [-ε, ε]^d, not the Euclidean ball.
- `neighbour_max: true` (with `zerostep_q_at: real`): one target per real pair,
  the max over neighbours and successors (the code takes max over both), not the
  mean over neighbours of the squared errors (Algorithm 3 line 36).
- `neighbour_actor: target`: a*_k = μ⁻(s*_k), the target actor, as the code does.
- `sample_aggregate: min`: min instead of max over the imagined targets (the
  code's pessimistic use_min; with neighbour_max also over neighbours).
- `model_layers`, `model_activation` (null: `layers`, `activation`): the state
  model's own hidden layers and activation (the code's Gaussian model: 2 ReLU layers).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Callable, ClassVar, NamedTuple

import jax
import jax.numpy as jnp
import optax

from possjax import buffer as replay
from possjax import optim
from possjax.agents import ddpg
from possjax.agents.base import Agent, ConfigError, Transition
from possjax.agents.ddpg import ACState, DDPGConfig
from possjax.agents.dqn import td_target
from possjax.agents.hyper import hyper
from possjax.networks import concat, mlp
from possjax.validation import OPTIONAL_RATE, POSITIVE, Choice, Flag, Integer, Real

VARIANTS = ("zerostep", "onestep")
STATE_MODELS = ("gaussian", "quantile")
AGGREGATES = {"max": (jnp.max, jnp.argmax), "min": (jnp.min, jnp.argmin)}  # the aggregate and the index of its sample


@dataclass(frozen=True)
class OneStepConfig(DDPGConfig):
    """One-step possibilistic model-based learning (thesis Algorithm 4, Section 5.2) on the DDPG actor-critic."""

    name: ClassVar[str] = "onestep"
    state_model: str = hyper("gaussian", Choice(STATE_MODELS),
                             doc="gaussian: mean-variance network, NLL (5.3.2); quantile: τ and 1-τ networks, "
                                 "pinball (5.3.1)")
    quantile_tau: float = hyper(0.1, Real(0.0, 0.5, low_open=True, high_open=True), traced=True,
                                doc="quantile bounds τ and 1-τ (thesis: 0.1 and 0.9)")
    samples: int = hyper(5, POSITIVE, doc="n imagined successors per transition; the target is the max over them")
    plan_every: int = hyper(50, POSITIVE, doc="env steps between planning updates (a multiple of train_every)")
    model_lr: float | None = hyper(None, OPTIONAL_RATE, traced=True, doc="state-model Adam rate (null: lr)")
    reward_lr: float | None = hyper(None, OPTIONAL_RATE, traced=True, doc="reward-model Adam rate (null: lr)")
    predict_delta: bool = hyper(True, Flag(), doc="the state model predicts s' - s (true) or s' itself (false)")
    model_layers: int | None = hyper(None, Integer(0, nullable=True),
                                     doc="hidden layers of the state model (null: layers)")
    model_activation: str | None = hyper(None, Choice(("relu", "sigmoid"), nullable=True),
                                         doc="hidden activation of the state model, relu or sigmoid (null: "
                                             "activation)")
    reward_inputs: str = hyper("sas", Choice(("sas", "ss")),
                               doc="the reward model's inputs: sas, g(s, a, s') (Algorithms 3-4); ss, R(s, s') (the "
                                   "thesis code)")
    sample_aggregate: str = hyper("max", Choice(tuple(AGGREGATES)),
                                  doc="the imagined targets' aggregate: max (optimistic, the thesis) or min (the "
                                      "code's pessimistic use_min)")
    plan_probability: float | None = hyper(None, Real(0.0, 1.0, nullable=True), traced=True,
                                           doc="null: a planning update every plan_every env steps; p: each update "
                                               "uses the imagined targets instead of the real ones with probability "
                                               "p (the code's rl_p; plan_every unused)")
    min_log_std: float = hyper(-10.0, Real(), traced=True, doc="clip of the Gaussian state model's log σ")
    max_log_std: float = hyper(2.0, Real(), traced=True)
    imagined_termination: bool = hyper(False, Flag(),
                                       doc="true: an imagined successor the env calls terminal (its predicate on "
                                           "observations, MuJoCo envs) is not bootstrapped")


@dataclass(frozen=True)
class ZeroStepConfig(OneStepConfig):
    """Zero-step possibilistic model-based learning (thesis Algorithm 3, Section 5.1) on the DDPG actor-critic."""

    name: ClassVar[str] = "zerostep"
    neighbours: int = hyper(5, POSITIVE, doc="K neighbour states drawn uniformly from the ε-ball around each "
                                             "sampled state")
    radius: float = hyper(0.01, Real(0.0), traced=True, doc="ε; Figure B.6: 0.01 beats 0.05 on Hopper")
    neighbourhood: str = hyper("ball", Choice(("ball", "cube")),
                               doc="where the K neighbours are drawn: ball, the Euclidean ε-ball; cube, s + [-ε, ε]^d "
                                   "(the thesis code)")
    neighbour_actor: str = hyper("online", Choice(("online", "target")),
                                 doc="a*_k from the online actor μ_φ (Algorithm 3 line 27) or the target actor μ⁻ "
                                     "(target, the thesis code)")
    zerostep_q_at: str = hyper("neighbour", Choice(("neighbour", "real")),
                               doc="regress Q(s*, a*) (Section 5.1, default) or Q(s, a) (Algorithm 3 line 36: "
                                   "\"real\")")
    neighbour_max: bool = hyper(False, Flag(),
                                doc="with zerostep_q_at=real: true, one target per (s, a), the max over neighbours "
                                    "too (the thesis code); false, the mean over neighbours of the squared errors")


CONFIGS = {"onestep": OneStepConfig, "zerostep": ZeroStepConfig}

# The numeric keys some code path never reads, and the choices that read them (possjax.agents.base):
# `lr` is only what a null actor_lr, critic_lr, model_lr or reward_lr falls back to (`ddpg.lr_cfg`);
# quantile_tau is the quantile state model's, the log σ clip the Gaussian one's (`state_model`).
READ_ONLY_WITH = {
    "lr": {"actor_lr": (None,), "critic_lr": (None,), "model_lr": (None,), "reward_lr": (None,)},
    "quantile_tau": {"state_model": ("quantile",)},
    "min_log_std": {"state_model": ("gaussian",)},
    "max_log_std": {"state_model": ("gaussian",)},
}


class MBState(NamedTuple):
    ac: ACState
    model: dict  # state-model params (quantile: both networks, stacked on a leading axis of 2)
    reward: dict  # reward-model params
    model_opt: optax.OptState
    reward_opt: optax.OptState


def plan_every_updates(cfg) -> int:
    """`plan_every` is given in env steps; the loop counts it in updates (train_every env steps each)."""
    return int(cfg["plan_every"]) // int(cfg["train_every"])


def check(spec, cfg) -> None:
    ddpg.check(spec, cfg)
    plan_every, train_every = cfg["plan_every"], cfg["train_every"]
    if plan_every % train_every:
        raise ConfigError(
            f"algo.plan_every ({plan_every}) must be a positive multiple of algo.train_every ({train_every}): "
            "a planning update happens after every plan_every/train_every real-transition updates.")
    if cfg["name"] == "zerostep" and cfg["neighbour_max"] and cfg["zerostep_q_at"] != "real":
        raise ConfigError("algo.neighbour_max=true needs algo.zerostep_q_at=real: one target per real pair "
                          "(s, a), the max over its neighbours; Q(s*, a*) of each neighbour has its own target.")
    if cfg["imagined_termination"] and spec.termination_on_obs is None:
        raise ConfigError(f"algo.imagined_termination needs the env's termination predicate on observations; "
                          f"env={spec.name} has none (its spec's termination_on_obs is None; Hopper and Walker2d "
                          "have one).")


# ----------------------------------------------------------------- state models


def normal(key, shape):
    """Standard normal samples by Box-Muller: exact, and on CPU ~10x faster than
    `jax.random.normal` (whose inverse-erf transform dominated the planning update)."""
    size = math.prod(shape)
    u = jax.random.uniform(key, (2, (size + 1) // 2), jnp.float32, minval=jnp.finfo(jnp.float32).tiny)
    radius, angle = jnp.sqrt(-2.0 * jnp.log(u[0])), (2.0 * jnp.pi) * u[1]
    return jnp.concatenate([radius * jnp.cos(angle), radius * jnp.sin(angle)])[:size].reshape(shape)


def rowwise(fn):
    """Apply `fn` (arrays [..., d] -> [..., *out]) on inputs flattened to [N, d]: XLA's CPU
    matmuls are ~2x faster on 2-D operands than with several leading batch axes."""

    def apply(*xs):
        lead = xs[0].shape[:-1]
        out = fn(*(x.reshape(-1, x.shape[-1]) for x in xs))
        return out.reshape(*lead, *out.shape[1:])

    return apply


class StateModel(NamedTuple):
    init: Callable  # key -> params
    loss: Callable  # (params, obs[B, d], action[B, A], next_obs[B, d]) -> scalar
    sample: Callable  # (params, obs[..., d], action[..., A], key, n) -> next obs [n, ..., d]
    predict: Callable  # (params, obs[..., d], action[..., A]) -> point prediction of s' (mean; quantiles: midpoint)


def pinball(target, prediction, tau):
    """The quantile (pinball) loss max((τ - 1) e, τ e) of the error e = target - prediction."""
    error = target - prediction
    return jnp.maximum((tau - 1.0) * error, tau * error)


def gaussian_nll(next_obs, mean, log_std):
    """Σ_d log σ_d + (s'_d - μ_d)² / (2 σ_d²), Section 5.3.2 (without the constant)."""
    return jnp.sum(log_std + 0.5 * ((next_obs - mean) * jnp.exp(-log_std)) ** 2, axis=-1)


def state_model(spec, cfg) -> StateModel:
    dim = spec.obs_shape[-1]
    delta = bool(cfg["predict_delta"])
    own = {"layers": cfg["model_layers"], "activation": cfg["model_activation"]}  # null: the shared ones
    cfg = {**cfg, **{k: v for k, v in own.items() if v is not None}}
    lo_log_std, hi_log_std = cfg["min_log_std"], cfg["max_log_std"]
    example = concat(jnp.zeros(spec.obs_shape, jnp.float32), jnp.zeros((spec.action_dim,), jnp.float32))

    def offset(obs):
        return obs if delta else 0.0

    if cfg["state_model"] == "gaussian":
        net = mlp(cfg, 2 * dim)

        def head(params, obs, action):
            out = net.apply(params, concat(obs, action))
            mean, log_std = out[..., :dim], out[..., dim:]
            return offset(obs) + mean, jnp.clip(log_std, lo_log_std, hi_log_std)

        def loss(params, obs, action, next_obs):
            mean, log_std = head(params, obs, action)
            return jnp.mean(gaussian_nll(next_obs, mean, log_std))

        def sample(params, obs, action, key, n):
            mean, log_std = head(params, obs, action)
            return mean + jnp.exp(log_std) * normal(key, (n, *mean.shape))

        return StateModel(lambda key: net.init(key, example), loss, sample, lambda *x: head(*x)[0])

    tau = cfg["quantile_tau"]
    taus = jnp.array([tau, 1.0 - tau], jnp.float32)
    net = mlp(cfg, dim)

    def bounds(params, obs, action):
        """[2, ..., d]: the τ and the 1-τ quantile, one network each."""
        x = concat(obs, action)
        return offset(obs) + jax.vmap(net.apply, in_axes=(0, None))(params, x)

    def loss(params, obs, action, next_obs):
        q = bounds(params, obs, action)
        per_net = pinball(next_obs[None], q, taus[:, None, None]).sum(-1).mean(-1)  # [2]
        return per_net.sum()  # the two networks' losses; their parameters are disjoint

    def sample(params, obs, action, key, n):
        lo, hi = bounds(params, obs, action)
        return lo + (hi - lo) * jax.random.uniform(key, (n, *lo.shape), lo.dtype)

    def predict(params, obs, action):
        return bounds(params, obs, action).mean(0)

    return StateModel(lambda key: jax.vmap(lambda k: net.init(k, example))(jax.random.split(key, 2)), loss, sample,
                      predict)


# ----------------------------------------------------------------- imagined targets


def continuation(successors, terminal_fn):
    """1 where an imagined successor bootstraps, 0 where `terminal_fn` (None: never) calls it terminal."""
    if terminal_fn is None:
        return 1.0
    return 1.0 - terminal_fn(successors).astype(jnp.float32)


def onestep_targets(reward, terminated, next_obs, successors, policy, reward_fn, value_fn, gamma, terminal_fn=None):
    """Two-step returns y_i = r + γ (1 - terminated) [g(s', μ(s'), S_i) + γ c(S_i) Q⁻(S_i, μ(S_i))]: [n, B].

    `successors` [n, B, d] are the S_i ~ P(·|s', μ(s')); `policy`, `reward_fn`,
    `value_fn` are the bootstrap policy, the reward model and Q⁻(S, μ(S));
    c(S) = 1 unless `terminal_fn(S)` (see `continuation`).
    """
    first = jnp.broadcast_to(next_obs, successors.shape)
    action = policy(first)
    imagined = reward_fn(first, action, successors) + gamma * continuation(successors, terminal_fn) * value_fn(successors)
    return reward + gamma * (1.0 - terminated.astype(jnp.float32)) * imagined


def zerostep_targets(neighbours, actions, successors, reward_fn, value_fn, gamma, terminal_fn=None):
    """One-step returns y_{k,i} = g(s*_k, a*_k, s'_{k,i}) + γ c(s'_{k,i}) Q⁻(s'_{k,i}, μ(s'_{k,i})): [n, K, B]."""
    first = jnp.broadcast_to(neighbours, successors.shape)
    action = jnp.broadcast_to(actions, (*successors.shape[:-1], actions.shape[-1]))
    return reward_fn(first, action, successors) + gamma * continuation(successors, terminal_fn) * value_fn(successors)


def cube(key, centre, radius, k):
    """k points uniform in the cube centre + [-radius, radius]^d around each centre: [k, *centre.shape]."""
    return centre + radius * jax.random.uniform(key, (k, *centre.shape), centre.dtype, -1.0, 1.0)


def ball(key, centre, radius, k):
    """k points uniform in the Euclidean ball of `radius` around each centre: [k, *centre.shape]."""
    k_dir, k_len = jax.random.split(key)
    direction = normal(k_dir, (k, *centre.shape))
    direction = direction / jnp.maximum(jnp.linalg.norm(direction, axis=-1, keepdims=True), 1e-12)
    length = radius * jax.random.uniform(k_len, (k, *centre.shape[:-1], 1), centre.dtype) ** (1.0 / centre.shape[-1])
    return centre + length * direction


# ----------------------------------------------------------------- the planners
#
# A planner, `onestep_plan` or `zerostep_plan`, maps one agent state's networks (`Models`), a batch of real
# transitions and a key to the imagined targets of one planning update (see `imagine_with_successors`).


class Models(NamedTuple):
    """One agent state's networks as the planners call them: functions of [..., d] arrays (see `models_of`)."""

    actor: Callable  # obs -> μ_φ(obs), the online actor
    target_actor: Callable  # obs -> μ⁻(obs), the target actor
    policy: Callable  # obs -> the action DDPG bootstraps with (μ⁻ or μ_φ: `target_actor`, see ddpg.py)
    value: Callable  # obs -> Q⁻(obs, policy(obs))
    reward: Callable  # (s, a, s') -> g(s, a, s'), the reward model (reward_inputs=ss: R(s, s'))
    successors: Callable  # (obs, action, key) -> [n, *obs.shape]: n samples of P(·|obs, action), the state model


def models_of(ac: ddpg.ActorCritic, model: StateModel, reward_fn: Callable, n: int, state: MBState) -> Models:
    """`state`'s networks as `Models`: `reward_fn` is (reward params, s, a, s') -> r̂, n the successors per pair."""
    s = state.ac
    value_fn = rowwise(lambda obs: ac.target_value(s, obs)[:, None])
    rewards = rowwise(lambda obs, action, nxt: reward_fn(state.reward, obs, action, nxt)[:, None])

    def successors(obs, action, key):  # [n, *obs.shape]
        flat = model.sample(state.model, obs.reshape(-1, obs.shape[-1]), action.reshape(-1, action.shape[-1]),
                            key, n)
        return flat.reshape(n, *obs.shape)

    return Models(actor=rowwise(lambda obs: ac.policy(s.actor, obs)),
                  target_actor=rowwise(lambda obs: ac.policy(s.target_actor, obs)),
                  policy=rowwise(lambda obs: ac.bootstrap_policy(s, obs)),
                  value=lambda obs: value_fn(obs)[..., 0],
                  reward=lambda *x: rewards(*x)[..., 0],
                  successors=successors)


class Targets(NamedTuple):
    """What both planners' targets need besides the models."""

    gamma: float
    aggregate: Callable  # (y, axis) -> the aggregate over samples: jnp.max (sample_aggregate=max) or jnp.min
    terminal_fn: Callable | None = None  # imagined_termination: the env's predicate on observations; None: never


class Neighbourhood(NamedTuple):
    """The zero-step planner's neighbours and the pairs its critic regresses (config keys in brackets)."""

    draw: Callable  # (key, centre, radius, k) -> [k, *centre.shape]: `ball` (neighbourhood=ball) or `cube` (cube)
    radius: float  # ε (radius)
    k: int  # K, neighbours per real state (neighbours)
    target_actor: bool = False  # a*_k = μ⁻(s*_k), the code's (neighbour_actor=target); else μ_φ(s*_k) (online)
    q_at_real: bool = False  # regress Q(s, a), the real pair (zerostep_q_at=real); else Q(s*_k, a*_k) (neighbour)
    neighbour_max: bool = False  # one target per real pair, also aggregated over neighbours (neighbour_max)


def onestep_plan(models: Models, targets: Targets, batch: Transition, key):
    """Section 5.2: n successors S_i ~ P(·|s', μ(s')) of each real s' and their two-step returns
    (`onestep_targets`); the critic regresses the real pair (s, a).

    Returns (obs [B, d], action [B, A], target [B], y [n, B], successors [n, B, d]).
    """
    first_action = models.policy(batch.next_obs)
    successors = models.successors(batch.next_obs, first_action, key)  # [n, B, d]
    y = onestep_targets(batch.reward, batch.terminated, batch.next_obs, successors, models.policy, models.reward,
                        models.value, targets.gamma, targets.terminal_fn)
    return batch.obs, batch.action, targets.aggregate(y, axis=0), y, successors


def zerostep_plan(models: Models, targets: Targets, neighbourhood: Neighbourhood, batch: Transition, key):
    """Section 5.1: K neighbours s*_k of each real s, a*_k = μ_φ(s*_k), n successors s'_{k,i} of each and
    their one-step returns (`zerostep_targets`).

    Returns (q_obs [N, d], q_action [N, A], target [N], y [n, K, B], successors [n, K, B, d]): N = K B pairs,
    or the B real pairs with neighbour_max.
    """
    nb = neighbourhood
    k_ball, k_model = jax.random.split(key)
    neighbours = nb.draw(k_ball, batch.obs, nb.radius, nb.k)  # [K, B, d]
    # a* = μ_φ(s*), whose value is learned (Algorithm 3 line 27); the code's a* = μ⁻(s*) with neighbour_actor=target
    actions = (models.target_actor if nb.target_actor else models.actor)(neighbours)
    successors = models.successors(neighbours, actions, k_model)  # [n, K, B, d]
    y = zerostep_targets(neighbours, actions, successors, models.reward, models.value, targets.gamma,
                         targets.terminal_fn)
    target = targets.aggregate(y, axis=0)  # [K, B]
    if nb.neighbour_max:  # the code: one target per real pair, also aggregated over neighbours
        return batch.obs, batch.action, targets.aggregate(target, axis=0), y, successors
    if nb.q_at_real:  # Algorithm 3 line 36's reading
        q_obs = jnp.broadcast_to(batch.obs, neighbours.shape)
        q_action = jnp.broadcast_to(batch.action, actions.shape)
    else:  # Section 5.1's: Q_θ(s*_k, a*_k)
        q_obs, q_action = neighbours, actions
    flat = lambda x: x.reshape(-1, x.shape[-1])  # noqa: E731
    return flat(q_obs), flat(q_action), target.reshape(-1), y, successors


def neighbourhood_of(cfg) -> Neighbourhood:
    """The zerostep config's `Neighbourhood` (an onestep config has no radius or neighbours)."""
    return Neighbourhood(draw=cube if cfg["neighbourhood"] == "cube" else ball,
                         radius=cfg["radius"], k=int(cfg["neighbours"]),
                         target_actor=cfg["neighbour_actor"] == "target",
                         q_at_real=cfg["zerostep_q_at"] == "real",
                         neighbour_max=cfg["neighbour_max"])


def planner(cfg, targets: Targets) -> Callable:
    """The variant's planner, configured: (Models, Transition, key) -> its imagined targets (see above)."""
    if cfg["name"] == "onestep":
        return lambda models, batch, key: onestep_plan(models, targets, batch, key)
    neighbourhood = neighbourhood_of(cfg)
    return lambda models, batch, key: zerostep_plan(models, targets, neighbourhood, batch, key)


# ----------------------------------------------------------------- the agent


def reward_model(cfg):
    """The reward model g(s, a, s') (reward_inputs=ss: R(s, s')): its network, its input (s, a, s') -> x,
    and (params, s, a, s') -> r̂."""
    net = mlp(cfg, 1)
    of_ss = cfg["reward_inputs"] == "ss"

    def inputs(obs, action, next_obs):
        return concat(obs, next_obs) if of_ss else concat(obs, action, next_obs)

    def reward_fn(params, obs, action, next_obs):
        return net.apply(params, inputs(obs, action, next_obs))[..., 0]

    return net, inputs, reward_fn


class Parts(NamedTuple):
    """What the agent's functions (`init`, `update`, `plan`, `diagnose`, ...) share; `build` makes it."""

    ac: ddpg.ActorCritic
    model: StateModel
    reward_net: object  # the reward model's network (`networks.MLP`, `reward_model`)
    reward_inputs: Callable  # (s, a, s') -> the reward network's input
    reward_fn: Callable  # (reward params, s, a, s') -> r̂
    model_opt: optax.GradientTransformation
    reward_opt: optax.GradientTransformation
    planner: Callable  # (Models, Transition, key) -> imagined targets: `onestep_plan` or `zerostep_plan` (`planner`)
    samples: int  # n successors per imagined pair
    gamma: float
    plan_probability: float | None  # null: `plan` every plan_every env steps; p: `real_or_imagined` in `update`
    env_terminated: Callable | None  # the env's termination predicate on observations, None if it has none
    aggregated_sample: Callable  # (y, axis) -> the index of the sample the aggregate picks (argmax or argmin)
    onestep: bool  # variant onestep (else zerostep)
    obs0: jax.Array  # zero observation and action, the networks' example inputs
    act0: jax.Array


def imagine_with_successors(parts: Parts, state: MBState, batch: Transition, key):
    """The optimistic imagined targets of one planning update.

    Returns the (obs, action) pairs the critic regresses, their targets
    (max over samples), all targets before the max (samples first) and the
    imagined successors they bootstrap from ([n, ..., d], aligned with them).
    """
    return parts.planner(models_of(parts.ac, parts.model, parts.reward_fn, parts.samples, state), batch, key)


def imagine(parts: Parts, state: MBState, batch: Transition, key):
    return imagine_with_successors(parts, state, batch, key)[:4]


def init(parts: Parts, key) -> MBState:
    k_ac, k_model, k_reward = jax.random.split(key, 3)
    model_params = parts.model.init(k_model)
    reward_params = parts.reward_net.init(k_reward, parts.reward_inputs(parts.obs0, parts.act0, parts.obs0))
    return MBState(parts.ac.init(k_ac), model_params, reward_params, parts.model_opt.init(model_params),
                   parts.reward_opt.init(reward_params))


def act(parts: Parts, state: MBState, obs, key, explore):
    return parts.ac.act(state.ac, obs, key, explore)


def train_models(parts: Parts, state: MBState, batch: Transition):
    """One step of the state model (its loss) and of the reward model (MSE against r): (state, both losses)."""
    model_loss, model_grads = jax.value_and_grad(parts.model.loss)(state.model, batch.obs, batch.action,
                                                                   batch.next_obs)
    model_params, m_opt = optim.step(parts.model_opt.update, state.model, model_grads, state.model_opt)

    def reward_loss_fn(params):
        return jnp.mean((parts.reward_fn(params, batch.obs, batch.action, batch.next_obs) - batch.reward) ** 2)

    reward_loss, reward_grads = jax.value_and_grad(reward_loss_fn)(state.reward)
    reward_params, r_opt = optim.step(parts.reward_opt.update, state.reward, reward_grads, state.reward_opt)
    return MBState(state.ac, model_params, reward_params, m_opt, r_opt), model_loss, reward_loss


def update(parts: Parts, state: MBState, batch: Transition, key):
    """Real-transition training (Algorithm 3/4 lines 7-20): models, critic, actor, targets."""
    new, model_loss, reward_loss = train_models(parts, state, batch)
    if parts.plan_probability is None:
        ac_state, metrics = parts.ac.update(state.ac, batch, key)
    else:
        ac_state, metrics = real_or_imagined(parts, new, batch, key)
    metrics.update(model_loss=model_loss, reward_loss=reward_loss)
    return new._replace(ac=ac_state), metrics


def real_or_imagined(parts: Parts, state: MBState, batch: Transition, key):
    """`plan_probability`: one critic step on the imagined targets (with the models just trained, as the
    code orders it) with probability p, else on the real ones; then the actor step. The real pairs are
    repeated as often as the imagined regression has pairs per sample, so one critic step serves both."""
    ac = parts.ac
    k_coin, k_imagine = jax.random.split(key)
    q_obs, q_action, plan_target, _ = imagine(parts, state, batch, k_imagine)
    real_target = td_target(batch.reward, batch.terminated, ac.target_value(state.ac, batch.next_obs), parts.gamma)
    copies = q_obs.shape[0] // batch.obs.shape[0]
    tile = lambda x: jnp.broadcast_to(x, (copies, *x.shape)).reshape(-1, *x.shape[1:])  # noqa: E731
    planned = jax.random.uniform(k_coin) < parts.plan_probability
    pick = lambda imagined, real: jnp.where(planned, imagined, tile(real))  # noqa: E731
    ac_state, loss, value = ac.critic_step(state.ac, pick(q_obs, batch.obs), pick(q_action, batch.action),
                                           pick(plan_target, real_target))
    ac_state, actor_loss = ac.actor_step(ac_state, batch.obs)
    metrics = {"loss": loss, "actor_loss": actor_loss, "q_mean": value.mean(),
               "planned": planned.astype(jnp.float32)}
    return ac.after_update(ac_state), metrics


def plan(parts: Parts, state: MBState, batch: Transition, key):
    """Planning update: critic on the imagined targets (mean over neighbours and batch), actor, targets."""
    ac = parts.ac
    q_obs, q_action, target, y = imagine(parts, state, batch, key)
    ac_state, loss, _ = ac.critic_step(state.ac, q_obs, q_action, target)
    ac_state, actor_loss = ac.actor_step(ac_state, batch.obs)
    metrics = {"loss": loss, "actor_loss": actor_loss, "target_mean": target.mean(),
               "optimism": (y.max(0) - y.mean(0)).mean()}
    return state._replace(ac=ac.after_update(ac_state)), metrics


def diagnose(parts: Parts, state: MBState, buffer, key, window):
    """DDPG's diagnostics (ddpg.py) and, on a batch drawn like a planning batch (held out: no model or
    critic step saw it as its batch), the models' and the imagined targets':

    - `model_error`: mean squared error of the state model's point prediction of s' (per component);
    - `reward_error`: mean squared error of g(s, a, s') against the observed r;
    - `target_gap`: imagined optimistic target minus the real-transition target
      r + γ (1 - terminated) Q⁻(s', μ⁻(s')) of the same batch transition (zerostep: of every
      neighbour target against its centre's real target; the neighbour's action is μ(s*), not a);
    - with an env predicate (the spec's `termination_on_obs`): `imagined_terminal`, the fraction of
      imagined successors it calls terminal, and `argmax_terminal`, the fraction of targets whose
      maximising successor is one: above `imagined_terminal`, the optimistic max prefers falls.
    """
    ac = parts.ac
    k_recent, k_batch, k_imagine = jax.random.split(key, 3)
    metrics = ac.diagnose(state.ac, buffer, k_recent, window)
    batch = replay.sample(buffer, k_batch, ddpg.DIAGNOSTIC_SAMPLES)
    predicted = parts.model.predict(state.model, batch.obs, batch.action)
    reward = parts.reward_fn(state.reward, batch.obs, batch.action, batch.next_obs)
    _, _, target, y, successors = imagine_with_successors(parts, state, batch, k_imagine)
    real = td_target(batch.reward, batch.terminated, ac.target_value(state.ac, batch.next_obs), parts.gamma)
    metrics.update(model_error=jnp.mean((predicted - batch.next_obs) ** 2),
                   reward_error=jnp.mean((reward - batch.reward) ** 2),
                   target_gap=jnp.mean(target.reshape(-1, real.shape[0]) - real))
    if parts.env_terminated is not None:
        falls = parts.env_terminated(successors).astype(jnp.float32)  # [n, ..., B], aligned with y
        picked = jnp.take_along_axis(falls, parts.aggregated_sample(y, axis=0)[None], axis=0)[0]
        # onestep imagines nothing after a real terminal transition (its target is r): leave those out
        live = jnp.broadcast_to(1.0 - batch.terminated.astype(jnp.float32) if parts.onestep else 1.0,
                                picked.shape)
        metrics.update(imagined_terminal=(falls * live).sum() / (falls.shape[0] * live.sum()),
                       argmax_terminal=(picked * live).sum() / live.sum())
    return metrics


class ModelBased(NamedTuple):
    """The agent's pieces; `imagine` is exposed for tests."""

    ac: ddpg.ActorCritic
    model: StateModel
    reward_fn: Callable  # (reward params, s, a, s') -> r̂
    imagine: Callable  # (MBState, Transition, key) -> (q_obs, q_action, target, all targets)
    agent: Agent
    diagnose: Callable  # (MBState, ReplayBuffer, key, window) -> metrics (see `diagnose`)


def parts_of(spec, cfg) -> Parts:
    """The networks, optimisers and planner of the config, read from it."""
    ac = ddpg.actor_critic(spec, cfg)
    model = state_model(spec, cfg)
    reward_net, reward_inputs, reward_fn = reward_model(cfg)
    model_opt = optim.adam(ddpg.lr_cfg(cfg, "model_lr"))
    reward_opt = optim.adam(ddpg.lr_cfg(cfg, "reward_lr"))
    gamma, n = cfg["gamma"], int(cfg["samples"])
    env_terminated = spec.termination_on_obs  # diagnostics; also the targets' with imagined_termination
    terminal_fn = env_terminated if cfg["imagined_termination"] else None
    aggregate, aggregated_sample = AGGREGATES[cfg["sample_aggregate"]]
    return Parts(ac, model, reward_net, reward_inputs, reward_fn, model_opt, reward_opt,
                 planner(cfg, Targets(gamma, aggregate, terminal_fn)), n, gamma, cfg["plan_probability"],
                 env_terminated, aggregated_sample, cfg["name"] == "onestep",
                 jnp.zeros(spec.obs_shape, jnp.float32), jnp.zeros((spec.action_dim,), jnp.float32))


def build(spec, cfg) -> ModelBased:
    variant = cfg["name"]
    if variant not in VARIANTS:
        raise ConfigError(f"model_based builds {', '.join(VARIANTS)}, not {variant!r}.")
    parts = parts_of(spec, cfg)
    ac = parts.ac
    bound = lambda fn: functools.partial(fn, parts)  # noqa: E731
    episode_end = None if ac.episode_end is None else (lambda state: state._replace(ac=ac.episode_end(state.ac)))
    planning = parts.plan_probability is None  # else the imagined targets are used inside `update` (real_or_imagined)
    agent = Agent(init=bound(init), act=bound(act), update=bound(update), plan=bound(plan) if planning else None,
                  plan_every=plan_every_updates(cfg) if planning else 0, diagnose=bound(diagnose),
                  episode_end=episode_end)
    return ModelBased(ac, parts.model, parts.reward_fn, bound(imagine), agent, agent.diagnose)


def make(spec, cfg) -> Agent:
    return build(spec, cfg).agent
