"""The functional environment interface every env in `envs/` implements.

An environment is a stateless object of pure functions (gymnax-style):

    obs, state = env.reset(key, params)
    obs, state, reward, terminated, truncated, info = env.step(key, state, action, params)

`step` auto-resets: when an episode ends (terminated or truncated) the returned
`obs`/`state` already belong to a fresh episode and `info["final_obs"]` holds the
true last observation of the finished one (what a learner must bootstrap from on
truncation). An env that declares per-episode quantities (`EnvSpec.episode_info`)
adds them to `info` from the state the step reached (`Environment.step_info`).
Subclasses implement only the dynamics, `reset_env` and `step_env`; the time limit
and auto-reset live here once.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np


@dataclasses.dataclass(frozen=True)
class EnvSpec:
    """What an agent needs to know about an environment (static, hashable)."""

    name: str
    obs_shape: tuple[int, ...]
    max_episode_steps: int
    num_actions: int | None = None  # discrete action count, None if continuous
    action_low: tuple[float, ...] | None = None  # continuous bounds, None if discrete
    action_high: tuple[float, ...] | None = None
    # The observations' dtype as the env returns them and the buffer stores them: bool for 0/1 grids (MinAtar),
    # int32 for a one-hot index; networks read them as float32.
    obs_dtype: str = "float32"
    # Set when the observation stands for a one-hot vector of this length: it is then the index of the 1 (an int32
    # of shape ()), or -1 where the vector is all zeros; the first layer of a network reads that weight row.
    one_hot_size: int | None = None
    # The env's own termination test written on its observations, obs[..., d] -> bool[...] (True: terminal), for
    # the states a model imagines (observations, not env states); None where the env has none. The env that owns
    # the rule sets it (a MuJoCo walker from its healthy ranges), so a wrapper that copies the spec keeps it. A
    # module-level function or a frozen dataclass, not a closure: two builds of one env then have equal specs.
    termination_on_obs: Callable[[jax.Array], jax.Array] | None = None
    # Keys of `Environment.step_info` that hold a quantity of the whole episode so far (DeepSea's bad-episode flag):
    # the training loop logs each one's value on the step that ends an episode, one value per episode, beside its
    # return (metrics.csv). Empty for most envs, whose steps and logs then carry nothing more.
    episode_info: tuple[str, ...] = ()
    # Set when the flat observation is an image of this (height, width, channels), flattened in that order (gymnax's
    # MinAtar grids): a convolutional first layer (`algo.torso=conv`) reads it back as that image.
    obs_grid: tuple[int, int, int] | None = None

    @property
    def discrete(self) -> bool:
        return self.num_actions is not None

    @property
    def obs_size(self) -> int:
        """The length of the feature vector an observation stands for (what a first layer's fan-in is)."""
        return self.one_hot_size if self.one_hot_size is not None else int(np.prod(self.obs_shape, dtype=np.int64))

    @property
    def action_dim(self) -> int:
        """Number of action components (continuous) or 1 for a discrete action."""
        return 1 if self.discrete else len(self.action_low)

    def describe_actions(self) -> str:
        if self.discrete:
            return f"discrete ({self.num_actions} actions)"
        return f"continuous ({self.action_dim}-dimensional box)"


class TimeLimitState(NamedTuple):
    """Env-specific state plus the step counter of the current episode."""

    env_state: Any
    time: jax.Array  # int32, steps taken in the current episode


class Environment:
    """Base class: subclasses set `spec` and implement the two dynamics methods."""

    spec: EnvSpec
    # XLA compile options every program that steps this env is compiled with (`jax.jit(..., compiler_options=)`).
    xla_options: dict | None = None

    @property
    def default_params(self) -> Any:
        return None

    # --- to implement -------------------------------------------------------
    def reset_env(self, key: jax.Array, params: Any) -> tuple[jax.Array, Any]:
        """Start an episode: returns (obs, env_state)."""
        raise NotImplementedError

    def step_env(self, key: jax.Array, env_state: Any, action: jax.Array, params: Any):
        """One transition without time limit: returns (obs, env_state, reward, terminated)."""
        raise NotImplementedError

    def step_info(self, env_state: Any, params: Any) -> dict:
        """What the env keeps of the episode so far, read off the state a step reached (before an auto-reset
        replaces it): one array of shape () for each key of `spec.episode_info`. Nothing by default."""
        return {}

    # --- shared -------------------------------------------------------------
    def reset(self, key: jax.Array, params: Any = None) -> tuple[jax.Array, TimeLimitState]:
        params = self.default_params if params is None else params
        obs, env_state = self.reset_env(key, params)
        return obs, TimeLimitState(env_state, jnp.zeros((), jnp.int32))

    def step(self, key: jax.Array, state: TimeLimitState, action: jax.Array, params: Any = None):
        params = self.default_params if params is None else params
        key_step, key_reset = jax.random.split(key)
        obs, env_state, reward, terminated = self.step_env(key_step, state.env_state, action, params)
        time = state.time + 1
        terminated = jnp.asarray(terminated, jnp.bool_)
        truncated = (time >= self.spec.max_episode_steps) & ~terminated
        done = terminated | truncated
        reset_obs, reset_state = self.reset_env(key_reset, params)
        next_obs = jnp.where(done, reset_obs, obs)
        next_env_state = jax.tree.map(lambda r, s: jnp.where(done, r, s), reset_state, env_state)
        next_state = TimeLimitState(next_env_state, jnp.where(done, 0, time).astype(jnp.int32))
        info = {"final_obs": obs, **self.step_info(env_state, params)}
        return next_obs, next_state, jnp.asarray(reward, jnp.float32), terminated, truncated, info

    def render(self, state: TimeLimitState, params: Any = None) -> np.ndarray:
        """RGB frame (H, W, 3) uint8 of one (unbatched) state; optional per env."""
        raise NotImplementedError(f"{self.spec.name} has no renderer")

    @property
    def has_renderer(self) -> bool:
        return type(self).render is not Environment.render

    def render_frames(self, states: TimeLimitState, params: Any = None) -> list[np.ndarray]:
        """The frames of a recorded sequence of states (every leaf with a leading time axis), one `render`
        each; an env whose renderer is costly to set up overrides this to set it up once."""
        count = len(jax.tree.leaves(states)[0])
        return [self.render(jax.tree.map(lambda x: x[t], states), params) for t in range(count)]


def flat_observation(obs) -> jax.Array:
    """Every leaf of an observation pytree raveled into one float32 vector: the 1-D observation every agent takes,
    from an adapted env's images, grids or dicts."""
    leaves = [jnp.ravel(leaf).astype(jnp.float32) for leaf in jax.tree.leaves(obs)]
    return leaves[0] if len(leaves) == 1 else jnp.concatenate(leaves)


def one_hot_index(vector: jax.Array) -> jax.Array:
    """The index of the 1 of a one-hot vector, -1 if it is all zeros (int32, shape ())."""
    return jnp.where(jnp.any(vector != 0), jnp.argmax(vector), -1).astype(jnp.int32)


class ObservationNoise(Environment):
    """Wraps an env so every observation it returns is corrupted by N(0, std²).

    The underlying state evolves exactly as in the wrapped env; only what the agent
    sees is noisy (this is the thesis's StochasticCartPole). Its spec is the wrapped
    env's under a new name, so it keeps the wrapped env's rules, `termination_on_obs`
    among them.
    """

    def __init__(self, env: Environment, std: float, name: str):
        self.env = env
        self.std = std
        self.spec = dataclasses.replace(env.spec, name=name)
        self.xla_options = env.xla_options

    @property
    def default_params(self):
        return self.env.default_params

    def _noisy(self, key, obs):
        return obs + self.std * jax.random.normal(key, obs.shape, obs.dtype)

    def reset_env(self, key, params):
        key_env, key_noise = jax.random.split(key)
        obs, state = self.env.reset_env(key_env, params)
        return self._noisy(key_noise, obs), state

    def step_env(self, key, env_state, action, params):
        key_env, key_noise = jax.random.split(key)
        obs, state, reward, terminated = self.env.step_env(key_env, env_state, action, params)
        return self._noisy(key_noise, obs), state, reward, terminated

    def step_info(self, env_state, params):
        return self.env.step_info(env_state, params)

    def render(self, state, params=None):
        return self.env.render(state, params)

    @property
    def has_renderer(self) -> bool:
        return self.env.has_renderer

    def render_frames(self, states, params=None):
        return self.env.render_frames(states, params)
