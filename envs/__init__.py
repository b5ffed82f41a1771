"""Pure-JAX environments behind one functional interface (see `possjax.envs.core`).

    from possjax import envs
    env, params = envs.make("cartpole")

Environments are registered by name with a factory that imports its module only
when asked for, so `make("cartpole")` never pays for MuJoCo or Box2D imports.
"""

from __future__ import annotations

import importlib
from typing import Any, Callable

from possjax.envs.core import EnvSpec, Environment, ObservationNoise, TimeLimitState

__all__ = ["EnvSpec", "Environment", "ObservationNoise", "TimeLimitState", "make", "register", "names"]

# name -> "module:factory"; the factory takes no arguments and returns an Environment.
_REGISTRY: dict[str, str] = {
    "cartpole": "possjax.envs.cartpole:make_cartpole",
    "stochastic_cartpole": "possjax.envs.cartpole:make_stochastic_cartpole",
    "lunar_lander": "possjax.envs.lunar_lander:make_lunar_lander",
    "sparse_lunar_lander": "possjax.envs.lunar_lander:make_sparse_lunar_lander",
    "hopper": "possjax.envs.mujoco:make_hopper",
    "sparse_hopper": "possjax.envs.mujoco:make_sparse_hopper",
    "walker2d": "possjax.envs.mujoco:make_walker2d",
    "sparse_walker2d": "possjax.envs.mujoco:make_sparse_walker2d",
    "two_state": "possjax.envs.two_state:make_two_state",
}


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


def make(name: str) -> tuple[Environment, Any]:
    """Build the registered env `name`; returns (env, default params)."""
    env = _factory(name)()
    return env, env.default_params
