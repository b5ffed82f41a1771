"""Pure-JAX environments behind one functional interface (see `possjax.envs.core`).

    from possjax import envs
    env, params = envs.make("cartpole")

Environments are registered by name with a factory that imports its module only
when asked for, so `make("cartpole")` never pays for MuJoCo or Box2D imports.
Options (the `env` config group's keys other than `name`) are passed to `make`:
`time_limit` works for every env, the others go to the env's factory, e.g.
`make("sparse_lunar_lander", time_limit=0, terminal_reward="awake")`.
"""

from __future__ import annotations

import dataclasses
import importlib
from typing import Any, Callable

from possjax.envs.core import EnvSpec, Environment, ObservationNoise, TimeLimitState

__all__ = ["EnvSpec", "Environment", "ObservationNoise", "TimeLimitState", "make", "options", "register", "names",
           "NO_TIME_LIMIT"]

# name -> "module:factory"; the factory takes no arguments and returns an Environment.
_REGISTRY: dict[str, str] = {
    "cartpole": "possjax.envs.cartpole:make_cartpole",
    "stochastic_cartpole": "possjax.envs.cartpole:make_stochastic_cartpole",
    "lunar_lander": "possjax.envs.lunar_lander:make_lunar_lander",
    "sparse_lunar_lander": "possjax.envs.lunar_lander:make_sparse_lunar_lander",
    "sparse_cartpole": "possjax.envs.cartpole:make_sparse_cartpole",
    "hopper": "possjax.envs.mujoco:make_hopper",
    "sparse_hopper": "possjax.envs.mujoco:make_sparse_hopper",
    "walker2d": "possjax.envs.mujoco:make_walker2d",
    "sparse_walker2d": "possjax.envs.mujoco:make_sparse_walker2d",
    "half_cheetah": "possjax.envs.mujoco:make_half_cheetah",
    "sparse_half_cheetah": "possjax.envs.mujoco:make_sparse_half_cheetah",
    "two_state": "possjax.envs.two_state:make_two_state",
}

# time_limit=0: no time limit. Episodes then end only by termination; the step counter
# (int32) would need 68 years of 1 kHz stepping to reach this.
NO_TIME_LIMIT = 2**31 - 1


def register(name: str, factory: str | Callable[[], Environment]) -> None:
    """Register an env under `name`: a "module:function" path or a callable."""
    _REGISTRY[name] = factory


def names() -> list[str]:
    return sorted(_REGISTRY)


def _factory(name: str) -> Callable[[], Environment]:
    if name not in _REGISTRY:
        raise ValueError(f"Unknown env {name!r}. Registered envs: {', '.join(names())}.")
    factory = _REGISTRY[name]
    if callable(factory):
        return factory
    module, func = factory.split(":")
    return getattr(importlib.import_module(module), func)


def make(name: str, time_limit: int | None = None, **options) -> tuple[Environment, Any]:
    """Build the registered env `name`; returns (env, default params).

    `time_limit`: None keeps the env's own limit (CartPole 500, LunarLander and MuJoCo 1000), N truncates
    after N steps, 0 removes the limit. Other options are the factory's keyword arguments; one it does
    not take raises ValueError naming the env.
    """
    factory = _factory(name)
    try:
        env = factory(**options)
    except TypeError as err:
        if not options:
            raise
        raise ValueError(f"env={name} takes no option {', '.join(sorted(options))} ({err}).") from None
    if time_limit is not None:
        if time_limit < 0:
            raise ValueError(f"env.time_limit must be null, 0 (no limit) or a positive number of steps, got {time_limit}.")
        env.spec = dataclasses.replace(env.spec, max_episode_steps=time_limit or NO_TIME_LIMIT)
    return env, env.default_params


def options(env_cfg) -> dict:
    """The `make` keyword arguments of an `env` config (a mapping): every key but `name`."""
    return {k: v for k, v in dict(env_cfg).items() if k != "name"}
