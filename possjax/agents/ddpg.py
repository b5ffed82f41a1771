"""DDPG: deterministic tanh actor, critic Q(s, a), Gaussian exploration, soft targets.

The actor-critic pieces live in `actor_critic(spec, cfg)` so the model-based
agents (`possjax.agents.model_based`, thesis Algorithms 3 and 4) share them rather
than copy them: they run exactly this real-transition update and add model
training and a planning update on top.

- actor μ(s) = mid + half * tanh(net(s)), with mid/half the centre and half-width of
  the env's action box, so every action is inside the box by construction;
- exploration: μ(s) + noise * half * N(0, I), clipped to the box (noise 0.1, the thesis's §6.3);
- critic target r + γ (1 - terminated) Q⁻(s', μ⁻(s')): bootstraps through
  truncation (time limit), not through termination;
- `target_actor: true` (default) bootstraps with the Polyak-averaged target actor
  μ⁻ as in DDPG (Lillicrap et al.) and the thesis's published code;
  `false` uses the online actor μ_φ(s') as Algorithms 3 and 4 write it;
- one update = one critic step, then one actor step (ascending Q_θ(s, μ_φ(s)) with
  the freshly updated critic, Algorithm 3 lines 18-19), then Polyak updates of both
  targets at rate `tau` (`target_update: update`); `target_update: episode` makes
  the Polyak update once per finished episode instead, as the thesis's code does
  (`training_loop_ac`; the loop calls the agent's `episode_end`);
- `actor_output: linear` is the thesis code's actor, μ(s) = net(s) with no tanh and
  exploration noise not clipped to the box (the env clamps the control, MuJoCo's
  ctrlrange; Gymnasium's control cost sees the unclipped action).

Diagnostics (`diagnose`, once per logged chunk, on `DIAGNOSTIC_SAMPLES` transitions
drawn from the chunk's own env steps; nothing per env step): `actor_saturation`,
the fraction of the actor's action components μ(s) within 1% of the half-range
from a bound (|μ - mid| > 0.99 half: a saturated tanh, whose gradient has
vanished); `critic_q`, the critic's Q(s, a) of those transitions;
`observed_return`, the discounted return the buffer holds from them on
(`possjax.buffer.observed_returns`: the rest of their episode, so the behaviour
policy of that chunk, exploration noise included; an episode not terminated in
the buffer, i.e. truncated or still running, gets the one bootstrapped tail
γ^k Q⁻(s_k, μ⁻(s_k)) at its last stored transition); `overestimation`, their mean
difference; `observed_complete`, the fraction whose return needed no tail.
On Hopper one DDPG seed of six (200k steps) stayed in that saturated state from its
first chunk with an accurate critic, and fell after 22 steps ever after: a tanh actor
at its bounds gets no gradient (docs/guides/hopper-collapse.md).
"""

from __future__ import annotations

import functools
from dataclasses import replace
from typing import Callable, ClassVar, NamedTuple

import jax
import jax.numpy as jnp
import optax

from possjax import buffer as replay
from possjax import optim
from possjax.agents.base import Agent
from possjax.types import PairingError, Transition
from possjax.agents.dqn import td_target
from possjax.hyper import config, hyper, typed
from possjax.networks import ACTIVATIONS, concat, mlp
from possjax.rules import COUNT, FRACTION, OPTIONAL_RATE, POSITIVE, RATE, Choice, Flag, Real


@config
class DDPGConfig:
    """DDPG (the thesis's continuous-action baseline): tanh actor scaled to the action box, critic Q(s, a)."""

    name: ClassVar[str] = "ddpg"
    hidden: int = hyper(128, POSITIVE,
                        doc="width of each hidden layer (actor, critic; and the models of zerostep/onestep)")
    layers: int = hyper(1, COUNT, doc="hidden layers (the thesis gives only the width, 128; 1 matches dqn.yaml, "
                                      "see the report); 0: a linear map")
    activation: str = hyper("relu", Choice(tuple(ACTIVATIONS)),
                            doc="hidden activation of every network: relu, or sigmoid (the thesis code's actor, "
                                "critic, reward and quantile models)")
    lr: float = hyper(1.0e-3, RATE, traced=True, doc="Adam, actor and critic")
    actor_lr: float | None = hyper(None, OPTIONAL_RATE, traced=True, doc="null: lr")
    critic_lr: float | None = hyper(None, OPTIONAL_RATE, traced=True, doc="null: lr")
    batch_size: int = hyper(256, POSITIVE)
    gamma: float = hyper(0.99, FRACTION, traced=True)
    tau: float = hyper(0.005, Real(0.0, 1.0, low_open=True), traced=True,
                       doc="Polyak rate of the soft target updates (actor and critic), per update")
    target_update: str = hyper("update", Choice(("update", "episode")),
                               doc="when the Polyak update happens: update (after every update) or episode (once "
                                   "per finished episode, the thesis code)")
    actor_output: str = hyper("tanh", Choice(("tanh", "linear")),
                              doc="tanh: μ(s) = mid + half·tanh(net(s)), noise clipped to the box; linear: net(s), "
                                  "unclipped (the thesis code; the env clamps ctrl)")
    noise: float = hyper(0.1, Real(0.0), traced=True,
                         doc="Gaussian exploration noise std, as a fraction of the action half-range; clipped to "
                             "the box")
    target_actor: bool = hyper(True, Flag(), doc="bootstrap with the target actor μ⁻ (DDPG); false: the online "
                                                 "actor μ_φ (Algorithms 3-4)")
    train_every: int = hyper(10, POSITIVE, doc="env steps per update")
    learning_starts: int = hyper(1000, COUNT, doc="env steps collected (by the untrained actor plus noise) before "
                                                  "the first update")
    buffer_size: int = hyper(100000, POSITIVE)
    max_grad_norm: float | None = hyper(None, OPTIONAL_RATE, traced=True,
                                        doc="clip the global gradient norm before Adam (null: no clipping)")


CONFIGS = {"ddpg": DDPGConfig}

DIAGNOSTIC_SAMPLES = 256  # transitions per chunk the diagnostics look at
SATURATED = 0.99  # |μ - mid| / half above this: within 1% of the half-range from a bound


class ACState(NamedTuple):
    actor: dict
    critic: dict
    target_actor: dict
    target_critic: dict
    actor_opt: optax.OptState
    critic_opt: optax.OptState


def check(spec, cfg) -> None:
    cfg = typed(CONFIGS, cfg)
    if spec.discrete:
        raise PairingError(
            f"algo={cfg.name} needs a continuous action space, but env={spec.name} has a "
            f"{spec.describe_actions()} action space."
        )


def lr_cfg(cfg, key):
    """The Adam config of one network: `<key>` overrides the shared `lr` when set."""
    lr = getattr(cfg, key)
    return replace(cfg, lr=cfg.lr if lr is None else lr)


# The numeric keys some code path never reads, and the choices that read them (possjax.agents.base):
# `lr` is only what a null actor_lr or critic_lr falls back to (`lr_cfg`).
READ_ONLY_WITH = {"lr": {"actor_lr": (None,), "critic_lr": (None,)}}


class ActorCritic(NamedTuple):
    """Pure pieces of a DDPG actor-critic, closed over the env spec and algo config."""

    init: Callable  # key -> ACState
    policy: Callable  # (actor params, obs[..., d]) -> action[..., A] in the box
    bootstrap_policy: Callable  # ACState, obs -> the action bootstrapped at obs (μ⁻ or μ_φ)
    q: Callable  # (critic params, obs[..., d], action[..., A]) -> value[...]
    target_value: Callable  # (ACState, obs[..., d]) -> Q⁻(obs, bootstrap action)
    act: Callable  # (ACState, obs, key, explore) -> action
    critic_step: Callable  # (ACState, obs[N, d], action[N, A], target[N]) -> ACState, loss, q
    actor_step: Callable  # (ACState, obs[N, d]) -> ACState, actor loss (= -mean Q)
    soft_update: Callable  # ACState -> ACState
    update: Callable  # (ACState, Transition, key) -> ACState, metrics: the DDPG update
    diagnose: Callable  # (ACState, ReplayBuffer, key, window) -> metrics, see the module docstring
    after_update: Callable  # ACState -> ACState: soft_update with target_update=update, else the identity
    episode_end: Callable | None  # ACState -> ACState: soft_update with target_update=episode, else None


def init_state(spec, actor_net, critic_net, actor_opt, critic_opt, key) -> ACState:
    """Fresh networks, their targets equal to them, and their optimiser states."""
    k_actor, k_critic = jax.random.split(key)
    obs = jnp.zeros(spec.obs_shape, jnp.float32)
    actor = actor_net.init(k_actor, obs)
    critic = critic_net.init(k_critic, concat(obs, jnp.zeros((spec.action_dim,), jnp.float32)))
    return ACState(actor, critic, actor, critic, actor_opt.init(actor), critic_opt.init(critic))


def critic_regression_step(q, critic_opt, state: ACState, obs, action, target):
    """One optimiser step of Q_θ on the mean squared error to `target`: (state, loss, Q(obs, action))."""
    target = jax.lax.stop_gradient(target)

    def loss_fn(params):
        value = q(params, obs, action)
        return jnp.mean((value - target) ** 2), value

    (loss, value), grads = jax.value_and_grad(loss_fn, has_aux=True)(state.critic)
    critic, opt = optim.step(critic_opt.update, state.critic, grads, state.critic_opt)
    return state._replace(critic=critic, critic_opt=opt), loss, value


def actor_ascent_step(policy, q, actor_opt, state: ACState, obs):
    """One optimiser step of μ_φ up the critic, on the loss -mean Q(obs, μ_φ(obs)): (state, loss)."""
    def loss_fn(params):
        return -jnp.mean(q(state.critic, obs, policy(params, obs)))

    loss, grads = jax.value_and_grad(loss_fn)(state.actor)
    actor, opt = optim.step(actor_opt.update, state.actor, grads, state.actor_opt)
    return state._replace(actor=actor, actor_opt=opt), loss


def diagnostics(policy, q, target_value, mid, half, gamma, max_episode_steps, state: ACState, buffer, key, window):
    """The module docstring's diagnostics on recent replayed pairs: the critic beside the observed return."""
    index = replay.recent_indices(buffer, key, DIAGNOSTIC_SAMPLES, window)
    batch = replay.gather(buffer, index)
    returns, steps, last = replay.observed_returns(buffer, index, gamma, max_episode_steps)
    complete = buffer.data.terminated[last]
    tail = jnp.where(complete, 0.0, gamma ** steps * target_value(state, buffer.data.next_obs[last]))
    observed, value = returns + tail, q(state.critic, batch.obs, batch.action)
    saturated = jnp.abs(policy(state.actor, batch.obs) - mid) > SATURATED * half
    return {"actor_saturation": saturated.mean(), "critic_q": value.mean(), "observed_return": observed.mean(),
            "overestimation": (value - observed).mean(), "observed_complete": complete.mean()}


def actor_critic(spec, cfg) -> ActorCritic:
    cfg = typed(CONFIGS, cfg)
    low = jnp.asarray(spec.action_low, jnp.float32)
    high = jnp.asarray(spec.action_high, jnp.float32)
    mid, half = (high + low) / 2.0, (high - low) / 2.0
    actor_net, critic_net = mlp(cfg, spec.action_dim), mlp(cfg, 1)
    actor_opt, critic_opt = optim.adam(lr_cfg(cfg, "actor_lr")), optim.adam(lr_cfg(cfg, "critic_lr"))
    gamma, tau, noise = cfg.gamma, cfg.tau, cfg.noise
    use_target_actor = bool(cfg.target_actor)
    linear = cfg.actor_output == "linear"
    per_episode = cfg.target_update == "episode"

    def policy(actor_params, obs):
        out = actor_net.apply(actor_params, obs)
        return out if linear else mid + half * jnp.tanh(out)

    def q(critic_params, obs, action):
        return critic_net.apply(critic_params, concat(obs, action))[..., 0]

    def bootstrap_policy(state, obs):
        return policy(state.target_actor if use_target_actor else state.actor, obs)

    def target_value(state, obs):
        return q(state.target_critic, obs, bootstrap_policy(state, obs))

    def act(state, obs, key, explore):
        action = policy(state.actor, obs)
        if not explore:
            return action
        action = action + noise * half * jax.random.normal(key, action.shape, action.dtype)
        return action if linear else jnp.clip(action, low, high)

    critic_step = functools.partial(critic_regression_step, q, critic_opt)
    actor_step = functools.partial(actor_ascent_step, policy, q, actor_opt)

    def soft_update(state):
        return state._replace(target_actor=optim.polyak(state.actor, state.target_actor, tau),
                              target_critic=optim.polyak(state.critic, state.target_critic, tau))

    def after_update(state):
        return state if per_episode else soft_update(state)

    def update(state, batch: Transition, key):
        del key
        target = td_target(batch.reward, batch.terminated, target_value(state, batch.next_obs), gamma)
        state, loss, value = critic_step(state, batch.obs, batch.action, target)
        state, actor_loss = actor_step(state, batch.obs)
        return after_update(state), {"loss": loss, "actor_loss": actor_loss, "q_mean": value.mean()}

    init = functools.partial(init_state, spec, actor_net, critic_net, actor_opt, critic_opt)
    diagnose = functools.partial(diagnostics, policy, q, target_value, mid, half, gamma, spec.max_episode_steps)
    return ActorCritic(init, policy, bootstrap_policy, q, target_value, act, critic_step, actor_step,
                       soft_update, update, diagnose, after_update, soft_update if per_episode else None)


def make(spec, cfg) -> Agent:
    cfg = typed(CONFIGS, cfg)
    ac = actor_critic(spec, cfg)
    return Agent(init=ac.init, act=ac.act, update=ac.update, diagnose=ac.diagnose, episode_end=ac.episode_end)
