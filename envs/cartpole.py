"""CartPole-v1 (gymnax's dynamics), StochasticCartPole (noisy observations) and SparseCartPole."""

from __future__ import annotations

import jax.numpy as jnp
from gymnax.environments.classic_control import cartpole as gx_cartpole

from possjax.envs.core import EnvSpec, Environment, ObservationNoise

# The thesis's StochasticCartPole corrupts the observation by N(0, 0.3²) per component, not the state.
STOCHASTIC_OBS_STD = 0.3


class CartPole(Environment):
    """Gymnasium's CartPole-v1: Euler integration, 500-step limit, reward 1 per step.

    The dynamics are gymnax's port; termination (|x| > 2.4 or |θ| > 12°) and the
    time limit are kept apart so truncated episodes can be bootstrapped.
    """

    spec = EnvSpec(name="cartpole", obs_shape=(4,), num_actions=2, max_episode_steps=500)

    def __init__(self):
        self._gx = gx_cartpole.CartPole()

    @property
    def default_params(self):
        return self._gx.default_params

    def reset_env(self, key, params):
        obs, state = self._gx.reset_env(key, params)
        return obs.astype(jnp.float32), state

    def step_env(self, key, env_state, action, params):
        obs, state, _, _, _ = self._gx.step_env(key, env_state, action, params)
        terminated = self._gx.is_terminated(state, params)
        # Gymnasium pays 1 on every step, the terminating one included.
        return obs.astype(jnp.float32), state, jnp.float32(1.0), terminated

    def render(self, state, params=None):
        from possjax.envs.render import render_cartpole

        s = state.env_state
        return render_cartpole(float(s.x), float(s.theta))


class SparseCartPole(CartPole):
    """CartPole paying 1 only on the step an episode reaches the time limit, 0 otherwise.

    The thesis code's SparseCartPole (`custom_env.py`): reward 1 when truncated, 0 on every other
    step, the failing one included. Same dynamics, termination and time limit as CartPole-v1.
    """

    spec = EnvSpec(name="sparse_cartpole", obs_shape=(4,), num_actions=2, max_episode_steps=500)

    def step(self, key, state, action, params=None):
        obs, state, _, terminated, truncated, info = super().step(key, state, action, params)
        return obs, state, truncated.astype(jnp.float32), terminated, truncated, info


def make_cartpole() -> CartPole:
    return CartPole()


def make_stochastic_cartpole() -> Environment:
    return ObservationNoise(CartPole(), STOCHASTIC_OBS_STD, name="stochastic_cartpole")


def make_sparse_cartpole() -> SparseCartPole:
    return SparseCartPole()
