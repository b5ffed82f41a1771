"""Registry of algorithms: `algo=<name>` on the CLI selects `possjax.agents.<module>`."""

from __future__ import annotations

import importlib
from types import ModuleType

from pathlib import Path

from possjax import hyper
from possjax.agents.base import Agent
from possjax.types import ConfigError

__all__ = ["Agent", "algo_config", "algo_dict", "complete", "config_class", "get", "names", "plan_every", "typed",
           "write_yaml"]

_REGISTRY = {
    "dqn": "possjax.agents.dqn",
    "pdqn": "possjax.agents.pdqn",
    "atomic": "possjax.agents.atomic",
    "ensemble": "possjax.agents.ensemble",
    "boot_dqn": "possjax.agents.ensemble",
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


def config_class(name: str) -> type:
    """The frozen dataclass of algo `name`'s hyperparameters (`possjax.hyper`)."""
    if name not in _REGISTRY:
        raise ConfigError(f"Unknown algo {name!r}. Registered algos: {', '.join(names())}.")
    return importlib.import_module(_REGISTRY[name]).CONFIGS[name]


def plan_every(algo_config) -> int:
    """Env steps between the planning updates of an algo's typed config (0: its agent never plans), from its
    module's `plan_every(cfg)` (`possjax.agents.base`)."""
    module = get(algo_config.name)
    return module.plan_every(algo_config) if hasattr(module, "plan_every") else 0


def algo_config(cfg):
    """The typed config (`possjax.hyper.typed`) of a run config's `algo` node: what `make` and `check` read, each
    key its config class has but the node lacks (an old run's) at its default."""
    return typed(algo_dict(cfg))


def typed(algo_cfg):
    """An algo's typed config as it is, or the typed config of an algo config's plain dict (`possjax.hyper.typed`,
    its algo found by the dict's name)."""
    return hyper.typed(get(algo_cfg["name"]).CONFIGS, algo_cfg) if isinstance(algo_cfg, dict) else algo_cfg


def algo_dict(cfg) -> dict:
    """The plain, complete dict (`complete`) of a run config's `algo` node: what a sweep's variants are made of."""
    from omegaconf import OmegaConf

    return complete(OmegaConf.to_container(cfg.algo, resolve=True))


def complete(algo_cfg: dict) -> dict:
    """The plain dict of an `algo` config (e.g. a run directory's saved one) with every key its dataclass has:
    a missing one at its default."""
    return hyper.complete(config_class(algo_cfg["name"]), algo_cfg)


def write_yaml(directory: Path) -> list[Path]:
    """(Re)generate every algo's `<name>.yaml` in `directory` from its dataclass; the paths written."""
    written = []
    for name in names():
        path = Path(directory) / f"{name}.yaml"
        path.write_text(hyper.yaml_text(name, config_class(name)))
        written.append(path)
    return written
