"""The two-state test MDP for possibilistic atomic Q-learning (thesis Appendix B, Figure B.4).

The thesis shows this environment only as a picture (Figure B.4, "Two-state test
environment with discount rate γ = 0.5") and reports that the policy that atomic
Q-learning converges to depends on the kernel width σ (Figure B.5). The picture is
not in our copy, so this is our definition, chosen to be the smallest MDP in which
the greedy maximum-expected-value policy can be trapped and σ decides whether it is:

    states   s0 "start" (every episode starts here), s1 "goal"
    actions  a0 "stay", a1 "switch"

    s0, a0:  reward 0.5, stay in s0                              (the safe trap)
    s0, a1:  reward 0,   go to s1 with probability 0.5, else stay in s0  (risky bridge)
    s1, a0:  reward 2,   stay in s1
    s1, a1:  reward 0,   go to s0

    γ = 0.5, nothing terminates; episodes are truncated after 10 steps (bootstrap).

Optimal values (closed form, V1 = 2/(1-γ) = 4, V0 = γ(V1 + V0)/2 => V0 = 4/3):

    Q*(s0, a0) = 0.5 + γ V0           = 7/6 ≈ 1.167
    Q*(s0, a1) = γ (V1 + V0) / 2      = 4/3 ≈ 1.333   <- optimal in s0
    Q*(s1, a0) = 2 + γ V1             = 4             <- optimal in s1
    Q*(s1, a1) = γ V0                 = 2/3

Why this shape: under ignorance (p = 1 everywhere) every action has the same
maximum expected value V_max, and the argmax tie-break picks a0; a0 in s0 pays at
once and is a trap. The optimal a1 pays nothing at once and only half the time
moves to s1, so a learner that trusts a single unlucky transition (small σ:
sharp kernel, possibility collapses on the last target) gives up on it, and a
learner with a kernel so wide that evidence barely moves the possibilities (huge
σ) is left with the tie-break. Rewards are >= 0, so atoms in [0, V_max] with
V_max >= 4 cover every return, and q·p(q) is an optimistic score (it would not
be with negative atoms).

Observations are the one-hot float32 vector of the state, shape (2,). The tables
are the env params (`TwoStateParams`), so variants are a params change; `tables()`
returns them as numpy arrays and `value_iteration` solves for Q*.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from possjax.envs.core import EnvSpec, Environment

GAMMA = 0.5
NUM_STATES = 2
NUM_ACTIONS = 2
MAX_EPISODE_STEPS = 10

BRIDGE_PROB = 0.5  # P(s1 | s0, a1)
TRAP_REWARD = 0.5  # R(s0, a0)
GOAL_REWARD = 2.0  # R(s1, a0)


class TwoStateParams(NamedTuple):
    transitions: jax.Array  # [S, A, S'] probabilities P(s' | s, a)
    rewards: jax.Array  # [S, A] reward R(s, a) (deterministic given s, a)


def tables(
    bridge_prob: float = BRIDGE_PROB, trap_reward: float = TRAP_REWARD, goal_reward: float = GOAL_REWARD
) -> tuple[np.ndarray, np.ndarray]:
    """The MDP as numpy tables: P[s, a, s'] (float64, rows sum to 1) and R[s, a]."""
    P = np.zeros((NUM_STATES, NUM_ACTIONS, NUM_STATES))
    P[0, 0, 0] = 1.0
    P[0, 1, 1], P[0, 1, 0] = bridge_prob, 1.0 - bridge_prob
    P[1, 0, 1] = 1.0
    P[1, 1, 0] = 1.0
    R = np.array([[trap_reward, 0.0], [goal_reward, 0.0]])
    return P, R


def value_iteration(P: np.ndarray, R: np.ndarray, gamma: float = GAMMA, tol: float = 1e-12) -> np.ndarray:
    """Q*[s, a] of a finite MDP by value iteration: Q <- R + γ Σ_s' P[s, a, s'] max_a' Q[s', a']."""
    Q = np.zeros_like(R, dtype=np.float64)
    for _ in range(10_000):
        Q_new = R + gamma * P @ Q.max(axis=1)
        if np.max(np.abs(Q_new - Q)) < tol:
            return Q_new
        Q = Q_new
    return Q


class TwoState(Environment):
    """Tabular two-state MDP of Figure B.4 (our definition; see the module docstring)."""

    spec = EnvSpec(
        name="two_state", obs_shape=(NUM_STATES,), num_actions=NUM_ACTIONS, max_episode_steps=MAX_EPISODE_STEPS
    )
    num_states = NUM_STATES
    gamma = GAMMA

    @property
    def default_params(self) -> TwoStateParams:
        P, R = tables()
        return TwoStateParams(jnp.asarray(P, jnp.float32), jnp.asarray(R, jnp.float32))

    @staticmethod
    def _obs(s):
        return jax.nn.one_hot(s, NUM_STATES, dtype=jnp.float32)

    def reset_env(self, key, params):
        s = jnp.zeros((), jnp.int32)
        return self._obs(s), s

    def step_env(self, key, env_state, action, params):
        s, a = env_state, jnp.asarray(action, jnp.int32)
        s_next = jax.random.choice(key, NUM_STATES, p=params.transitions[s, a]).astype(jnp.int32)
        reward = params.rewards[s, a]
        return self._obs(s_next), s_next, reward, jnp.zeros((), jnp.bool_)


def make_two_state() -> TwoState:
    return TwoState()
