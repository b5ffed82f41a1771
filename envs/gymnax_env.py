"""Every gymnax environment by name: `envs.make("gymnax/<id>")` wraps `gymnax.make(<id>)`.

One adapter for all of gymnax's registry (`gymnax.registered_envs`, ids registered
at runtime with `gymnax.register` included), no code per env:

- dynamics: gymnax's `reset_env` and `step_env`, which neither auto-reset nor apply
  the time limit (gymnax's `step` does both); possjax's core (`envs.core`) does them,
  with `max_episode_steps` = the params' `max_steps_in_episode`, so the episode
  length is gymnax's and truncation is told apart from termination;
- observations: every leaf flattened into one 1-D vector, the shape read off a traced
  reset. gymnax returns 0/1 grids as float32 (its MinAtar games build them as booleans,
  then cast), and its spaces only bound them to [0, 1]; the ids in `BINARY` are such
  grids and are given as bool (spec.obs_dtype): the replay buffer stores them as bits,
  a network reads them as float32. An env whose observation is a one-hot grid (DeepSea,
  `ONE_HOT`) gives the index of its 1 instead, declared as `spec.one_hot_size`: its
  buffer holds one int32 per observation, and a network's first layer reads one weight
  row (`possjax.networks`), not a product with the whole grid. tests/test_observations.py
  checks both tables on random rollouts;
- actions: `Discrete(n)` gives `num_actions = n`; `Box` gives `action_low/high`
  (its bounds broadcast to its shape), the agent's flat action reshaped back to it.

Termination. Up to 0.0.9 gymnax's `step_env` returned one `done` whose `is_terminal`
included `state.time >= params.max_steps_in_episode`, so a truncated episode read as
terminated and could not be bootstrapped. gymnax 1.0 split them: `step_env` returns
`terminated` without the time limit ("Time limits must not be folded into
`terminated`", its docs say), and the limit is `is_truncated` (`state.time >=
max_steps_in_episode`), applied only by `step`. So the `terminated` of `step_env`
already is "done and not time limit" and is passed on as it is; the time limit comes
back from the core's own counter against the same `max_steps_in_episode`. An older
gymnax, whose `step_env` has the same signature but the merged `done`, is refused
(it has no `is_truncated`). Checked on every id of gymnax 1.1 but MNISTBandit-bsuite
(it downloads MNIST): over random rollouts of twice the limit, `step_env`'s `terminated`
is the same with `max_steps_in_episode` lifted to 2**30. Where both happen on one step (DeepSea's last row is
reached in exactly `max_steps_in_episode` steps) gymnax flags both and the core keeps
termination (no bootstrap), as for every possjax env.

Two things of gymnax's `step` the core does not do: DeepSea's override carries its
bsuite diagnostics (`total_bad_episodes`, `denoised_return`) across resets, and these
state fields restart with each episode here (observations and rewards are the same);
and `info` from `step_env` is dropped (the core's `info` holds `final_obs`).

Termination predicate on observations (`EnvSpec.termination_on_obs`, for `imagined_termination`
of the model-based agents): none, the safe default, as gymnax defines termination on
its states.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from possjax.envs.core import EnvSpec, Environment, flat_observation, one_hot_index

PREFIX = "gymnax/"
# gymnax ids whose observation is a one-hot grid (all zeros once the episode has ended), given as its index.
ONE_HOT = {"DeepSea-bsuite": "the agent's cell of the size × size grid"}
# gymnax ids whose observations hold only 0 and 1, given as bool.
BINARY = {"Asterix-MinAtar", "Breakout-MinAtar", "Freeway-MinAtar", "Seaquest-MinAtar", "SpaceInvaders-MinAtar",
          "Catch-bsuite"}


class GymnaxEnv(Environment):
    """A gymnax env behind possjax's interface (see the module docstring)."""

    def __init__(self, env_id: str, **env_kwargs):
        import gymnax
        from gymnax.environments import spaces

        if env_id not in gymnax.registered_envs:
            raise ValueError(f"gymnax has no env {env_id!r}; its ids: {', '.join(gymnax.registered_envs)}.")
        self.gymnax_env, self._params = gymnax.make(env_id, **env_kwargs)
        if not hasattr(self.gymnax_env, "is_truncated"):  # gymnax < 1.0: its step_env's done holds the time limit
            raise ValueError("gymnax/<id> envs need gymnax >= 1.0, whose step_env keeps the time limit out of "
                             "`terminated`; this gymnax is older.")
        space = self.gymnax_env.action_space(self._params)
        if isinstance(space, spaces.Discrete):
            actions = {"num_actions": int(space.n)}
            self._action_shape = None
        elif isinstance(space, spaces.Box):
            shape = tuple(space.shape)
            low = np.broadcast_to(np.asarray(space.low, np.float32), shape).ravel()
            high = np.broadcast_to(np.asarray(space.high, np.float32), shape).ravel()
            actions = {"action_low": tuple(map(float, low)), "action_high": tuple(map(float, high))}
            self._action_shape = shape
        else:
            raise ValueError(f"gymnax/{env_id} has a {type(space).__name__} action space; possjax takes Discrete "
                             "and Box action spaces.")
        self._action_dtype = space.dtype
        self._one_hot, self._binary = env_id in ONE_HOT, env_id in BINARY
        raw = jax.eval_shape(lambda key: self.gymnax_env.reset_env(key, self._params)[0], jax.random.PRNGKey(0))
        grid = jax.eval_shape(flat_observation, raw)  # gymnax's observation, flattened
        obs = jax.eval_shape(self.observation, grid)  # as given here
        image = tuple(raw.shape) if isinstance(raw, jax.ShapeDtypeStruct) and len(raw.shape) == 3 else None
        self.spec = EnvSpec(name=PREFIX + env_id, obs_shape=obs.shape, obs_dtype=obs.dtype.name,
                            one_hot_size=grid.shape[0] if self._one_hot else None, obs_grid=image,
                            max_episode_steps=int(self._params.max_steps_in_episode), **actions)

    @property
    def default_params(self):
        return self._params

    def observation(self, obs) -> jax.Array:
        flat = flat_observation(obs)
        if self._one_hot:
            return one_hot_index(flat)
        return flat.astype(jnp.bool_) if self._binary else flat

    def reset_env(self, key, params):
        obs, state = self.gymnax_env.reset_env(key, params)
        return self.observation(obs), state

    def step_env(self, key, env_state, action, params):
        if self._action_shape is not None:
            action = jnp.reshape(action, self._action_shape)
        action = jnp.asarray(action, self._action_dtype)
        obs, state, reward, terminated, _ = self.gymnax_env.step_env(key, env_state, action, params)
        return self.observation(obs), state, jnp.reshape(reward, ()).astype(jnp.float32), terminated


def make_gymnax(env_id: str, **env_kwargs) -> GymnaxEnv:
    """`gymnax/<env_id>`; `env_kwargs` go to gymnax's constructor (e.g. DeepSea's `size`)."""
    return GymnaxEnv(env_id, **env_kwargs)
