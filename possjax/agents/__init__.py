"""Registry of algorithms: `algo=<name>` on the CLI selects `possjax.agents.<module>`."""

from __future__ import annotations

import importlib
from types import ModuleType

from possjax.agents.base import Agent, ConfigError, Transition

__all__ = ["Agent", "ConfigError", "Transition", "get", "names"]

_REGISTRY = {
    "dqn": "possjax.agents.dqn",
    "pdqn": "possjax.agents.pdqn",
    "atomic": "possjax.agents.atomic",
    "ensemble": "possjax.agents.ensemble",
    "mv_ensemble": "possjax.agents.mv_ensemble",
    "ddpg": "possjax.agents.ddpg",
    "zerostep": "possjax.agents.model_based",
    "onestep": "possjax.agents.model_based",
}


def names() -> list[str]:
    return sorted(_REGISTRY)


def get(name: str) -> ModuleType:
    if name not in _REGISTRY:
        raise ConfigError(f"Unknown algo {name!r}. Registered algos: {', '.join(names())}.")
    try:
        return importlib.import_module(_REGISTRY[name])
    except ModuleNotFoundError as err:  # registered but not written yet
        raise ConfigError(f"Algo {name!r} is registered but not available: {err}") from err
