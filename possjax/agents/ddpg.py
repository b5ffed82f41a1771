"""DDPG: deterministic tanh actor, critic Q(s, a), Gaussian exploration, soft targets.

The actor-critic pieces live in `actor_critic(spec, cfg)` so the model-based
agents (`possjax.agents.model_based`, thesis Algorithms 3 and 4) share them rather
than copy them: they run exactly this real-transition update and add model
training and a planning update on top.

- actor μ(s) = mid + half * tanh(net(s)), with mid/half the centre and half-width of
  the env's action box, so every action is inside the box by construction;
- exploration: μ(s) + noise * half * N(0, I), clipped to the box (noise 0.1, design.md);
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
at its bounds gets no gradient (README, "Lost seeds on Hopper").
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import optax

from possjax import buffer as replay
from possjax.agents.base import Agent, ConfigError, Transition, check_choice
from possjax.agents.dqn import adam, td_target
from possjax.networks import ACTIVATIONS, concat, mlp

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
    if spec.discrete:
        raise ConfigError(
            f"algo={cfg['name']} needs a continuous action space, but env={spec.name} has a "
            f"{spec.describe_actions()} action space. Use a discrete-action algo (dqn, pdqn, ensemble)."
        )
    check_choice(cfg, "activation", tuple(ACTIVATIONS), "relu")
    check_choice(cfg, "actor_output", ("tanh", "linear"), "tanh")
    check_choice(cfg, "target_update", ("update", "episode"), "update")


def lr_cfg(cfg, key):
    """The Adam config of one network: `<key>` overrides the shared `lr` when set."""
    lr = cfg.get(key)
    return {**cfg, "lr": cfg["lr"] if lr is None else lr}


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


def actor_critic(spec, cfg) -> ActorCritic:
    action_dim = spec.action_dim
    low = jnp.asarray(spec.action_low, jnp.float32)
    high = jnp.asarray(spec.action_high, jnp.float32)
    mid, half = (high + low) / 2.0, (high - low) / 2.0
    actor_net, critic_net = mlp(cfg, action_dim), mlp(cfg, 1)
    actor_opt, critic_opt = adam(lr_cfg(cfg, "actor_lr")), adam(lr_cfg(cfg, "critic_lr"))
    gamma, tau, noise = cfg["gamma"], cfg["tau"], cfg["noise"]
    use_target_actor = bool(cfg.get("target_actor", True))
    linear = cfg.get("actor_output", "tanh") == "linear"
    per_episode = cfg.get("target_update", "update") == "episode"

    def init(key):
        k_actor, k_critic = jax.random.split(key)
        obs = jnp.zeros(spec.obs_shape, jnp.float32)
        actor = actor_net.init(k_actor, obs)
        critic = critic_net.init(k_critic, concat(obs, jnp.zeros((action_dim,), jnp.float32)))
        return ACState(actor, critic, actor, critic, actor_opt.init(actor), critic_opt.init(critic))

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

    def critic_step(state, obs, action, target):
        target = jax.lax.stop_gradient(target)

        def loss_fn(params):
            value = q(params, obs, action)
            return jnp.mean((value - target) ** 2), value

        (loss, value), grads = jax.value_and_grad(loss_fn, has_aux=True)(state.critic)
        updates, opt = critic_opt.update(grads, state.critic_opt, state.critic)
        return state._replace(critic=optax.apply_updates(state.critic, updates), critic_opt=opt), loss, value

    def actor_step(state, obs):
        def loss_fn(params):
            return -jnp.mean(q(state.critic, obs, policy(params, obs)))

        loss, grads = jax.value_and_grad(loss_fn)(state.actor)
        updates, opt = actor_opt.update(grads, state.actor_opt, state.actor)
        return state._replace(actor=optax.apply_updates(state.actor, updates), actor_opt=opt), loss

    def soft_update(state):
        return state._replace(target_actor=optax.incremental_update(state.actor, state.target_actor, tau),
                              target_critic=optax.incremental_update(state.critic, state.target_critic, tau))

    def after_update(state):
        return state if per_episode else soft_update(state)

    def update(state, batch: Transition, key):
        del key
        target = td_target(batch.reward, batch.terminated, target_value(state, batch.next_obs), gamma)
        state, loss, value = critic_step(state, batch.obs, batch.action, target)
        state, actor_loss = actor_step(state, batch.obs)
        return after_update(state), {"loss": loss, "actor_loss": actor_loss, "q_mean": value.mean()}

    def diagnose(state, buffer, key, window):
        index = replay.recent_indices(buffer, key, DIAGNOSTIC_SAMPLES, window)
        batch = jax.tree.map(lambda x: x[index], buffer.data)
        returns, steps, last = replay.observed_returns(buffer, index, gamma, spec.max_episode_steps)
        complete = buffer.data.terminated[last]
        tail = jnp.where(complete, 0.0, gamma ** steps * target_value(state, buffer.data.next_obs[last]))
        observed, value = returns + tail, q(state.critic, batch.obs, batch.action)
        saturated = jnp.abs(policy(state.actor, batch.obs) - mid) > SATURATED * half
        return {"actor_saturation": saturated.mean(), "critic_q": value.mean(), "observed_return": observed.mean(),
                "overestimation": (value - observed).mean(), "observed_complete": complete.mean()}

    return ActorCritic(init, policy, bootstrap_policy, q, target_value, act, critic_step, actor_step,
                       soft_update, update, diagnose, after_update, soft_update if per_episode else None)


def make(spec, cfg) -> Agent:
    ac = actor_critic(spec, cfg)
    return Agent(init=ac.init, act=ac.act, update=ac.update, diagnose=ac.diagnose, episode_end=ac.episode_end)
