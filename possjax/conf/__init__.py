"""Where run configs come from: the library's defaults in this folder, and an application's additions.

This folder holds `run.yaml` (the run keys and the default env, algo and logger) and the groups `env/`,
`algo/` (generated from the algos' typed configs, `python -m possjax.agents`) and `logger/`. An application
with config groups of its own (presets, its command line's Hydra settings) keeps them in its own folder,
whose primary `config.yaml` puts this one on its Hydra search path (`pkg://possjax.conf`), and says so with
`use_app(folder, rules)`: `possjax.compose_config` then composes that `config.yaml`, and
`possjax.validation.check_values` also holds the keys it adds to `rules`.
"""

from __future__ import annotations

from pathlib import Path

DIR = Path(__file__).resolve().parent
RUN = "run"  # the library's primary config, run.yaml

_APPS: dict[Path, dict] = {}  # an application's folder -> the rules of the keys it adds (`use_app`)


def use_app(folder: str | Path, rules: dict | None = None) -> None:
    """Compose runs from `folder`'s config.yaml (the last folder given wins), whose keys beyond the library's
    obey `rules` ({"protocol.name": <rule>}, possjax.rules)."""
    folder = Path(folder).resolve()
    _APPS.pop(folder, None)
    _APPS[folder] = dict(rules or {})


def primary() -> tuple[Path, str]:
    """The folder and name of the config Hydra composes: the application's config.yaml, else run.yaml here."""
    return (next(reversed(_APPS)), "config") if _APPS else (DIR, RUN)


def folders() -> list[Path]:
    """Every folder a config group's files may be in: the application's first, then the library's."""
    return [*reversed(_APPS), DIR]


def app_rules() -> dict:
    """The rules of the keys the applications add."""
    return {key: rule for rules in _APPS.values() for key, rule in rules.items()}
