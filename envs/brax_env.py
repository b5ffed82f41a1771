"""Every brax environment by name: `envs.make("brax/<name>", backend=...)` wraps `brax.envs.get_environment`.

One adapter for brax's registry (ant, hopper, inverted_pendulum, reacher, ...), no code
per env. brax's env is the bare one: none of its training wrappers (`EpisodeWrapper`,
`AutoResetWrapper`, ...), because possjax's core (`envs.core`) applies the time limit
and the auto-reset itself and keeps truncation apart from termination:

- reset: `brax_env.reset(key)`; step: `brax_env.step(state, action)` (deterministic,
  the key is unused). The env state is brax's `State`; `state.done` (1.0 where an
  unhealthy hopper falls, an inverted pendulum tips over, ...) is the termination,
  which without `EpisodeWrapper` never holds the time limit;
- time limit: 1000 steps, brax's own training default (`brax.envs.create`'s
  `episode_length`);
- actions: `action_size` components in [-1, 1], the range brax's own agents act in
  (they squash with tanh, and brax does not rescale to the actuators): an actuator
  with a wider control range (inverted_pendulum's ±3) is driven within ±1, one with a
  narrower range is clamped to it by the physics;
- observations: `state.obs` as one float32 vector (every leaf of a dict observation
  flattened);
- env state: the leaves of brax's `State` that hold data. MJX's `Data` has zero-size
  fields (`act`, `plugin_state`, ... of a model without them), and the training loop's
  compiled chunk hands zero-size arrays back replicated rather than split by seed, so
  the next chunk would refuse them; they are left out of the state and made again (as
  zeros of their shape) where brax needs the whole `State`;
- `backend`: brax's physics pipeline, one of `BACKENDS`. The default is "mjx", not
  brax's own "generalized": brax 0.14's generalized, positional and spring pipelines
  check `MjModel.geom_solmix` when they start, a field MuJoCo 4 removed, so with
  MuJoCo >= 4 only mjx runs (the others are refused with that reason). MJX programs
  compile without YNNPACK dot fusions, as possjax's own MuJoCo envs do
  (`MujocoEnv.xla_options`, envs/mujoco.py, says why).

Termination on observations (`EnvSpec.termination_on_obs`, for the transitions a model
imagines): brax's hopper and walker2d test the health of possjax's Hopper and Walker2d
(envs/mujoco.py) on the same observation layout, concat(qpos[1:], clip(qvel, -10, 10)) with
obs[0] the torso height, so the adapter gives them that test with the ranges the brax env
was built with (its `healthy_*_range` arguments). It gives none where the brax env does not
terminate when unhealthy, where its observation holds the x position (the layout differs),
and for every other brax env.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from possjax.envs.core import EnvSpec, Environment, flat_observation

PREFIX = "brax/"
BACKENDS = ("generalized", "positional", "spring", "mjx")
MAX_EPISODE_STEPS = 1000
DEFAULT_BACKEND = "mjx"


class BraxEnv(Environment):
    """A brax env behind possjax's interface (see the module docstring)."""

    def __init__(self, name: str, backend: str = DEFAULT_BACKEND, **env_kwargs):
        from brax import envs as brax_envs

        known = sorted(brax_envs._envs)  # brax's registry (get_environment reads it; there is no public list)
        if name not in known:
            raise ValueError(f"brax has no env {name!r}; its envs: {', '.join(known)}.")
        if backend not in BACKENDS:
            raise ValueError(f"env.backend must be one of {', '.join(BACKENDS)} (brax's physics pipelines), "
                             f"got {backend!r}.")
        self.brax_env = brax_envs.get_environment(name, backend=backend, **env_kwargs)
        if backend == "mjx":
            self.xla_options = {"xla_cpu_experimental_ynn_fusion_type": ""}
        size = int(self.brax_env.action_size)
        try:
            state = jax.eval_shape(self.brax_env.reset, jax.random.PRNGKey(0))
        except AttributeError as err:  # brax's pipelines read MjModel fields newer MuJoCos dropped
            import mujoco

            raise ValueError(f"brax/{name} with env.backend={backend} cannot start on MuJoCo {mujoco.__version__} "
                             f"({err}); env.backend=mjx runs on it.") from None
        leaves, self._state_tree = jax.tree.flatten(state)
        self._empty_leaves = {i: leaf for i, leaf in enumerate(leaves) if leaf.size == 0}
        obs = jax.eval_shape(flat_observation, state.obs)
        self.spec = EnvSpec(name=PREFIX + name, obs_shape=obs.shape, max_episode_steps=MAX_EPISODE_STEPS,
                            action_low=(-1.0,) * size, action_high=(1.0,) * size,
                            termination_on_obs=termination_on_obs(self.brax_env))

    def _pack(self, state) -> tuple:
        """brax's State as the tuple of its leaves that hold data (see the module docstring)."""
        return tuple(leaf for i, leaf in enumerate(jax.tree.leaves(state)) if i not in self._empty_leaves)

    def _unpack(self, packed: tuple):
        filled = iter(packed)
        leaves = [jnp.zeros(self._empty_leaves[i].shape, self._empty_leaves[i].dtype) if i in self._empty_leaves
                  else next(filled) for i in range(self._state_tree.num_leaves)]
        return jax.tree.unflatten(self._state_tree, leaves)

    def reset_env(self, key, params):
        state = self.brax_env.reset(key)
        return flat_observation(state.obs), self._pack(state)

    def step_env(self, key, env_state, action, params):
        state = self.brax_env.step(self._unpack(env_state), jnp.asarray(action, jnp.float32))
        return (flat_observation(state.obs), self._pack(state), jnp.asarray(state.reward, jnp.float32),
                state.done > 0.5)


def termination_on_obs(brax_env):
    """The health test of brax's hopper or walker2d on its observation (see the module docstring); else None."""
    from brax.envs.hopper import Hopper
    from brax.envs.walker2d import Walker2d

    from possjax.envs.mujoco import HealthyRanges, UnhealthyObservation

    # brax keeps its constructor's arguments only as these private attributes
    if not isinstance(brax_env, (Hopper, Walker2d)) or not brax_env._terminate_when_unhealthy:
        return None
    if not brax_env._exclude_current_positions_from_observation:  # obs[0] would be x, not the height
        return None
    state = brax_env._healthy_state_range if isinstance(brax_env, Hopper) else None  # walker2d tests no state
    ranges = HealthyRanges(z=tuple(brax_env._healthy_z_range), angle=tuple(brax_env._healthy_angle_range),
                           state=None if state is None else tuple(state))
    return UnhealthyObservation(ranges, brax_env.sys.nq - 2)


def make_brax(name: str, backend: str = DEFAULT_BACKEND, **env_kwargs) -> BraxEnv:
    """`brax/<name>`; `env_kwargs` go to the brax env's constructor (e.g. hopper's `terminate_when_unhealthy`)."""
    return BraxEnv(name, backend, **env_kwargs)
