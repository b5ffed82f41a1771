"""Possibilistic model-based actor-critic: zero-step (Algorithm 3) and one-step (Algorithm 4).

Both run DDPG's real-transition update (`possjax.agents.ddpg`, reused, not
copied) and, in the same `update`, train

- a reward model g(s, a, s') by MSE against the observed reward (`reward_model`), and
- a state model of P(s' | s, a), `state_model`: `gaussian` (Section 5.3.2) or
  `quantile` (Section 5.3.1), in `possjax.agents.state_models`.

Every `plan_every` env steps the loop calls `plan`, one critic step on imagined
optimistic targets, then one actor step and the Polyak update (Algorithm 3 lines
40-42, Algorithm 4 lines 38-40). The targets are the planners'
(`possjax.agents.planners`): zerostep's from the ε-ball neighbours of each real
state (Section 5.1), onestep's two-step returns from each real successor (Section
5.2). `imagined_termination: true` (off by default) cuts the bootstrap at an
imagined successor that the env's own test on observations calls terminal.

On Hopper the method loses seeds to its optimistic targets; what `diagnose`'s metrics show and what
`imagined_termination` changes: docs/guides/hopper-collapse.md.

This module is the agent: its configs, `check`, its state (`MBState`), the parts its
functions share (`Parts`, made once by `build`) and the functions themselves.

The thesis's code (`loss_func.py`, ActorCriticLossMaxMaxFix_*) runs differently;
each difference is an option (protocol=thesis_code sets them; docs/guides/thesis-code.md).
Those of the planners and the state model are listed in their modules; the agent's:

- `plan_probability: p` (null: off): no separate planning update; each update
  regresses on the imagined targets instead of the real ones with probability p
  (the code's rl_p), else on r + γ Q⁻(s', μ⁻(s')). Under vmap one coin per seed
  selects between both targets, so the imagined ones are computed every update.
- `reward_inputs: ss`: the reward model is R(s, s') (the code's RewardModel), not g(s, a, s').
"""

from __future__ import annotations

import functools
from typing import Callable, ClassVar, NamedTuple

import jax
import jax.numpy as jnp
import optax

from possjax import buffer as replay
from possjax import optim
from possjax.agents import ddpg, state_models
from possjax.agents.base import Agent
from possjax.types import ConfigError, Transition
from possjax.agents.ddpg import ACState, DDPGConfig
from possjax.agents.dqn import td_target
from possjax.hyper import config, hyper, typed
from possjax.agents.planners import AGGREGATES, Models, Targets, planner
from possjax.agents.state_models import StateModel, state_model
from possjax.networks import concat, mlp
from possjax.rules import OPTIONAL_RATE, POSITIVE, Choice, Flag, Integer, Real

VARIANTS = ("zerostep", "onestep")


@config
class OneStepConfig(DDPGConfig):
    """One-step possibilistic model-based learning (thesis Algorithm 4, Section 5.2) on the DDPG actor-critic."""

    name: ClassVar[str] = "onestep"
    state_model: str = hyper("gaussian", Choice(state_models.KINDS),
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


@config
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


def plan_every(cfg) -> int:
    """Env steps between planning updates, as the loop's schedule reads them (`possjax.agents.plan_every`):
    `plan_every`, or 0 with `plan_probability` set (the imagined targets are then used inside `update`)."""
    cfg = typed(CONFIGS, cfg)
    return int(cfg.plan_every) if cfg.plan_probability is None else 0


def check(spec, cfg) -> None:
    cfg = typed(CONFIGS, cfg)
    ddpg.check(spec, cfg)
    plan_every, train_every = cfg.plan_every, cfg.train_every
    if plan_every % train_every:
        raise ConfigError(
            f"algo.plan_every ({plan_every}) must be a positive multiple of algo.train_every ({train_every}): "
            "a planning update happens after every plan_every/train_every real-transition updates.")
    if cfg.name == "zerostep" and cfg.neighbour_max and cfg.zerostep_q_at != "real":
        raise ConfigError("algo.neighbour_max=true needs algo.zerostep_q_at=real: one target per real pair "
                          "(s, a), the max over its neighbours; Q(s*, a*) of each neighbour has its own target.")
    if cfg.imagined_termination and spec.termination_on_obs is None:
        raise ConfigError(f"algo.imagined_termination needs the env's termination predicate on observations; "
                          f"env={spec.name} has none (its spec's termination_on_obs is None; Hopper and Walker2d "
                          "have one).")


# ----------------------------------------------------------------- the planners' view of a state


def rowwise(fn):
    """Apply `fn` (arrays [..., d] -> [..., *out]) on inputs flattened to [N, d]: XLA's CPU
    matmuls are ~2x faster on 2-D operands than with several leading batch axes."""

    def apply(*xs):
        lead = xs[0].shape[:-1]
        out = fn(*(x.reshape(-1, x.shape[-1]) for x in xs))
        return out.reshape(*lead, *out.shape[1:])

    return apply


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


# ----------------------------------------------------------------- the agent


def reward_model(cfg):
    """The reward model g(s, a, s') (reward_inputs=ss: R(s, s')): its network, its input (s, a, s') -> x,
    and (params, s, a, s') -> r̂."""
    net = mlp(cfg, 1)
    of_ss = cfg.reward_inputs == "ss"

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
    cfg = typed(CONFIGS, cfg)
    ac = ddpg.actor_critic(spec, cfg)
    model = state_model(spec, cfg)
    reward_net, reward_inputs, reward_fn = reward_model(cfg)
    model_opt = optim.adam(ddpg.lr_cfg(cfg, "model_lr"))
    reward_opt = optim.adam(ddpg.lr_cfg(cfg, "reward_lr"))
    gamma, n = cfg.gamma, int(cfg.samples)
    env_terminated = spec.termination_on_obs  # diagnostics; also the targets' with imagined_termination
    terminal_fn = env_terminated if cfg.imagined_termination else None
    aggregate, aggregated_sample = AGGREGATES[cfg.sample_aggregate]
    return Parts(ac, model, reward_net, reward_inputs, reward_fn, model_opt, reward_opt,
                 planner(cfg, Targets(gamma, aggregate, terminal_fn)), n, gamma, cfg.plan_probability,
                 env_terminated, aggregated_sample, cfg.name == "onestep",
                 jnp.zeros(spec.obs_shape, jnp.float32), jnp.zeros((spec.action_dim,), jnp.float32))


def build(spec, cfg) -> ModelBased:
    cfg = typed(CONFIGS, cfg)
    variant = cfg.name
    if variant not in VARIANTS:
        raise ConfigError(f"model_based builds {', '.join(VARIANTS)}, not {variant!r}.")
    parts = parts_of(spec, cfg)
    ac = parts.ac
    bound = lambda fn: functools.partial(fn, parts)  # noqa: E731
    episode_end = None if ac.episode_end is None else (lambda state: state._replace(ac=ac.episode_end(state.ac)))
    planning = plan_every(cfg) > 0  # else the imagined targets are used inside `update` (real_or_imagined)
    agent = Agent(init=bound(init), act=bound(act), update=bound(update), plan=bound(plan) if planning else None,
                  diagnose=bound(diagnose), episode_end=episode_end)
    return ModelBased(ac, parts.model, parts.reward_fn, bound(imagine), agent, agent.diagnose)


def make(spec, cfg) -> Agent:
    cfg = typed(CONFIGS, cfg)
    return build(spec, cfg).agent
