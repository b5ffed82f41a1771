"""The planners of the model-based agents: the optimistic imagined targets of one planning update.

A planner maps one agent state's networks (`Models`), a batch of real transitions
and a key to the (obs, action) pairs the critic regresses and their targets:

- `zerostep` (Section 5.1, `zerostep_plan`): K = `neighbours` states s*_k drawn
  uniformly from the ε-ball (ε = `radius`, Euclidean) around each sampled s,
  a*_k = μ_φ(s*_k), n = `samples` successors s'_{k,i} ~ P(·|s*_k, a*_k),
  y_{k,i} = g(s*_k, a*_k, s'_{k,i}) + γ Q⁻(s'_{k,i}, μ(s'_{k,i})), y_k = max_i y_{k,i},
  loss (1/K) Σ_k (Q(s*_k, a*_k) - y_k)².
  PROSE OVER PSEUDO-CODE: Algorithm 3 line 36 regresses Q_θ(s_j, a_j), the real
  pair, onto the neighbour targets; Section 5.1 regresses Q_θ(s*_k, a*_k), the
  neighbour pair the target was imagined from. We follow the prose
  (`zerostep_q_at: neighbour`); `zerostep_q_at: real` is the pseudo-code's reading.
- `onestep` (Section 5.2, `onestep_plan`): n successors S_i ~ P(·|s', μ(s')),
  R_i = g(s', μ(s'), S_i), y_i = r + γ R_i + γ² Q⁻(S_i, μ(S_i)), y = max_i y_i,
  loss (Q(s, a) - y)². A real transition that TERMINATED has no continuation, so
  its target is r (y = r + γ (1 - terminated) [R + γ Q⁻]); truncated ones
  bootstrap as usual.

Targets use the target critic Q⁻ (Algorithms 3-4; the prose writes Q_θ) and the
actor DDPG bootstraps with (`target_actor`, see ddpg.py). Neither model predicts
termination, so imagined transitions never terminate (as in the thesis), unless
`imagined_termination: true`: an imagined successor that the env's own termination
test on observations (its spec's `termination_on_obs`) calls terminal gets no
bootstrap, Q⁻(S) -> 0, as a real terminal transition gets none (`continuation`).

The thesis's code differs in these (protocol=thesis_code sets them; docs/guides/thesis-code.md):

- `neighbourhood: cube`: neighbours uniform in s + [-ε, ε]^d, not the Euclidean ball.
- `neighbour_max: true` (with `zerostep_q_at: real`): one target per real pair,
  the max over neighbours and successors (the code takes max over both), not the
  mean over neighbours of the squared errors (Algorithm 3 line 36).
- `neighbour_actor: target`: a*_k = μ⁻(s*_k), the target actor, as the code does.
- `sample_aggregate: min`: min instead of max over the imagined targets (the
  code's pessimistic use_min; with neighbour_max also over neighbours).
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp

from possjax.types import Transition
from possjax.agents.state_models import normal

AGGREGATES = {"max": (jnp.max, jnp.argmax), "min": (jnp.min, jnp.argmin)}  # the aggregate and the index of its sample


class Models(NamedTuple):
    """One agent state's networks as the planners call them: functions of [..., d] arrays."""

    actor: Callable  # obs -> μ_φ(obs), the online actor
    target_actor: Callable  # obs -> μ⁻(obs), the target actor
    policy: Callable  # obs -> the action DDPG bootstraps with (μ⁻ or μ_φ: `target_actor`, see ddpg.py)
    value: Callable  # obs -> Q⁻(obs, policy(obs))
    reward: Callable  # (s, a, s') -> g(s, a, s'), the reward model (reward_inputs=ss: R(s, s'))
    successors: Callable  # (obs, action, key) -> [n, *obs.shape]: n samples of P(·|obs, action), the state model


class Targets(NamedTuple):
    """What both planners' targets need besides the models."""

    gamma: float
    aggregate: Callable  # (y, axis) -> the aggregate over samples: jnp.max (sample_aggregate=max) or jnp.min
    terminal_fn: Callable | None = None  # imagined_termination: the env's test on observations; None: never


class Neighbourhood(NamedTuple):
    """The zero-step planner's neighbours and the pairs its critic regresses (config keys in brackets)."""

    draw: Callable  # (key, centre, radius, k) -> [k, *centre.shape]: `ball` (neighbourhood=ball) or `cube` (cube)
    radius: float  # ε (radius)
    k: int  # K, neighbours per real state (neighbours)
    target_actor: bool = False  # a*_k = μ⁻(s*_k), the code's (neighbour_actor=target); else μ_φ(s*_k) (online)
    q_at_real: bool = False  # regress Q(s, a), the real pair (zerostep_q_at=real); else Q(s*_k, a*_k) (neighbour)
    neighbour_max: bool = False  # one target per real pair, also aggregated over neighbours (neighbour_max)


# ----------------------------------------------------------------- imagined returns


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


# ----------------------------------------------------------------- neighbourhoods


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
    return Neighbourhood(draw=cube if cfg.neighbourhood == "cube" else ball,
                         radius=cfg.radius, k=int(cfg.neighbours),
                         target_actor=cfg.neighbour_actor == "target",
                         q_at_real=cfg.zerostep_q_at == "real",
                         neighbour_max=cfg.neighbour_max)


def planner(cfg, targets: Targets) -> Callable:
    """The variant's planner, configured: (Models, Transition, key) -> its imagined targets (see above)."""
    if cfg.name == "onestep":
        return lambda models, batch, key: onestep_plan(models, targets, batch, key)
    neighbourhood = neighbourhood_of(cfg)
    return lambda models, batch, key: zerostep_plan(models, targets, neighbourhood, batch, key)
