"""Sweeps of numeric hyperparameters, trained as ONE compiled program.

The numeric hyperparameters declared traced in the algo's config dataclass
(`hyper(..., traced=True)`, `possjax.hyper`: rates, discounts, widths, ...) are
inputs of the compiled training program, not constants baked into it: every lane
(one seed of one variant) gets its own values, and the agents read them as traced
scalars (`possjax.agents.base`). So configs that differ only in these values share
one program, and a sweep `sweep.algo.KEY=[v1,v2,...]` (several keys: their grid)
is the same program with more lanes: variants × seeds, variant-major.

Everything else (sizes, layer counts, schedules, buffer sizes, action rules,
losses, and whether a nullable value is null) shapes the program or picks its
code path; such keys cannot share one program and are refused in a sweep with a
pointer to `--multirun`. So is a key that the config's code path never reads (β of
pdqn's logvar rule under action_selection=mev): every variant would be the same run.
Each algo module declares those keys (`READ_ONLY_WITH`, `possjax.agents.base`).

On CPU every lane has its own XLA device, as every seed of a run has, which is what makes each variant's
numbers those of its run alone. Spreading the lanes over fewer devices would batch several on one device: a
program of other fusions and summation orders, with other numbers (`possjax.devices`). So a sweep of more lanes
than the process has CPU devices is refused with the fix: ask for them before JAX starts
(`possjax.devices.prepare_cpu(lanes)`), as `train_sweep(None, ...)` does when JAX has not started yet.
"""

from __future__ import annotations

import copy
import itertools
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from omegaconf import DictConfig, OmegaConf

from possjax import agents, checkpoint
from possjax import hyper
from possjax.agents.base import SET
from possjax.types import ConfigError
from possjax.validation import check_values

INPUT = "<input>"  # stands for a value in a program's cache key

SWEEP_CONFIG = "sweep.yaml"  # in a sweep's directory: its config (what resume= reads)
SWEEP_SUMMARY = "sweep.json"


def traced(algo: str) -> dict[str, str]:
    """{key: "int32" or "float32"}: the keys of algo `algo` the program takes as inputs (its dataclass's traced
    fields, `possjax.hyper`): numbers used only in arithmetic."""
    return hyper.traced(agents.config_class(algo))


def inputs(algo_config) -> dict[str, np.ndarray]:
    """The values the compiled program takes for one typed algo config (or its plain dict): its traced keys that
    are set (not null)."""
    algo_config = agents.typed(algo_config)
    keys = traced(algo_config.name)
    values = {k: getattr(algo_config, k) for k in sorted(keys)}
    return {k: np.asarray(v, keys[k]) for k, v in values.items() if v is not None}


def program_part(algo_cfg: dict) -> dict:
    """The algo config as the compiled program sees it: the input values replaced by a marker (null stays null)."""
    keys = traced(algo_cfg["name"])
    return {k: INPUT if k in keys and v is not None else v for k, v in algo_cfg.items()}


def unread(algo_cfg: dict) -> dict[str, dict]:
    """The traced keys of `algo_cfg` that are set but that its code path never reads, each with the
    choices that would read it (its algo module's `READ_ONLY_WITH`, see `possjax.agents.base`)."""
    declared = getattr(agents.get(algo_cfg["name"]), "READ_ONLY_WITH", {})
    return {key: condition for key, condition in declared.items()
            if algo_cfg.get(key) is not None and not any(_holds(algo_cfg.get(option), values)
                                                         for option, values in condition.items())}


def _holds(value, values) -> bool:
    return any(value is not None if v == SET else value is None if v is None else value == v for v in values)


def _show(value) -> str:
    """A config value as it is written on the command line."""
    return "null" if value is None else str(value).lower() if isinstance(value, bool) else str(value)


def _choices(option: str, values) -> str:
    """`algo.loss=kl or w2`, `algo.resample_below set`."""
    if tuple(values) == (SET,):
        return f"algo.{option} set"
    shown = [_show(v) for v in values]
    return f"algo.{option}=" + (shown[0] if len(shown) == 1 else f"{', '.join(shown[:-1])} or {shown[-1]}")


def _fix(option: str, values) -> str:
    value = values[0]
    return f"set algo.{option} to a number" if value == SET else f"add algo.{option}={_show(value)}"


def check_read(cfg: DictConfig, key: str, point: dict) -> None:
    """Raise ConfigError if the config's code path never reads the swept `key` (every variant would be the same
    run), naming the option that would make it count. `point`: the algo config of the sweep's first variant
    (every variant reads the same keys: the swept values are numbers, and the code paths are not swept)."""
    name = key.removeprefix("algo.")
    condition = unread(point).get(name)
    if condition is None:
        return
    algo = cfg.algo.name
    if not condition:
        raise ConfigError(f"sweep.{key}: algo={algo} never reads {name}, so every variant would be the same run.")
    sweeping = {k.removeprefix("algo.") for k in swept(cfg)}  # a swept option is a number in every variant
    has = ", ".join(f"{option} swept" if option in sweeping else
                    f"{option}={_show(point.get(option))}" if len(condition) > 1 else _show(point.get(option))
                    for option in condition)
    settable = [(option, values) for option, values in condition.items() if option not in sweeping]
    fix = _fix(*settable[0]) if settable else f"drop sweep.{key}"
    raise ConfigError(f"sweep.{key}: algo={algo} reads {name} only with "
                      f"{', or with '.join(_choices(o, v) for o, v in condition.items())} (this config has {has}), "
                      f"so every variant would be the same run; {fix}.")


def hydra_override(arg: str) -> str:
    """`sweep.algo.lr=[...]` as Hydra accepts it: `++` adds the key to the (empty) `sweep` node of config.yaml."""
    return "++" + arg if arg.startswith("sweep.") else arg


@dataclass(frozen=True)
class Variant:
    """One point of a sweep (a single run is the one variant with no name and no values)."""

    name: str  # its run directory inside the sweep's directory, e.g. "0-beta=0.25"
    values: dict  # the swept keys' values, e.g. {"algo.beta": 0.25}
    cfg: DictConfig  # its whole config, an ordinary run's (sweep: {})


def swept(cfg: DictConfig) -> dict[str, list]:
    """`cfg.sweep` as {"algo.KEY": [values]} in the order given."""
    out = {}

    def walk(node, prefix):
        for key, value in node.items():
            if isinstance(value, dict) and value:
                walk(value, f"{prefix}{key}.")
            else:
                out[f"{prefix}{key}"] = value

    walk(OmegaConf.to_container(cfg.sweep, resolve=True) if cfg.get("sweep") else {}, "")  # an empty node: {}
    return out


def _multirun(key: str, values) -> str:
    shown = ",".join(str(v) for v in values) if isinstance(values, list) else "a,b"
    return f"use --multirun instead: python -m experiments.run --multirun {key}={shown}"


def check_key(cfg: DictConfig, key: str, values, distinct: bool = True) -> None:
    """Raise ConfigError unless `sweep.KEY=values` can be vmapped in one program (`distinct`: a grid's values, each
    once; a list of points may repeat one key's value)."""
    if not key.startswith("algo.") or key.count(".") != 1:
        raise ConfigError(f"sweep.{key}: only the algo's numeric hyperparameters (sweep.algo.KEY) are vmapped in one "
                          f"program; {_multirun(key, values)}.")
    name = key.removeprefix("algo.")
    if name not in cfg.algo:
        raise ConfigError(f"sweep.{key}: algo={cfg.algo.name} has no key {name!r} "
                          f"(its keys: {', '.join(k for k in cfg.algo if k != 'name')}).")
    if name not in traced(cfg.algo.name):
        raise ConfigError(f"sweep.{key}: {key} shapes the compiled program or picks its code path (sizes, layer "
                          "counts, schedules, action rules, losses: anything but a number used in arithmetic), so "
                          f"its values cannot share one program; {_multirun(key, values)}.")
    if not isinstance(values, list) or not values:
        raise ConfigError(f"sweep.{key} must be a list of values, e.g. sweep.{key}=[0.1,0.2], got {values!r}.")
    if any(v is None for v in values):
        raise ConfigError(f"sweep.{key}: null switches {key}'s code path off, so it cannot share one program with "
                          f"numbers; {_multirun(key, values)}.")
    if distinct and len({repr(v) for v in values}) < len(values):
        raise ConfigError(f"sweep.{key} repeats a value: {values}.")


def variants(cfg: DictConfig) -> list[Variant]:
    """The grid of `cfg.sweep`'s values, one Variant per point (the last key varies fastest).

    Each variant's config is `cfg` with its values set and `sweep: {}`: the record of an
    ordinary run. Every variant is range-checked (`possjax.validation`), naming the
    variant; a key that cannot be swept is refused (`check_key`), and so is one the
    config's code path never reads (`check_read`).
    """
    grid = swept(cfg)
    if not grid:
        raise ConfigError("the sweep is empty: give at least one sweep.algo.KEY=[values].")
    for key, values in grid.items():
        check_key(cfg, key, values)
    first = OmegaConf.to_container(cfg.algo, resolve=True) | {k.removeprefix("algo."): v[0] for k, v in grid.items()}
    for key in grid:
        check_read(cfg, key, first)
    points = {}
    for index, point in enumerate(itertools.product(*grid.values())):
        values = dict(zip(grid, point))
        points[f"{index}-" + ",".join(f"{k.removeprefix('algo.')}={v!r}" for k, v in values.items())] = values
    return _variants(cfg, points)


def point_variants(cfg: DictConfig, points: dict[str, dict]) -> list[Variant]:
    """One Variant per named point, {name: {"algo.KEY": value, ...}}, in the order given (e.g. the trials a tuner's
    sampler proposed): every point sets the same keys, each of them a key a sweep may vary (`check_key`) and one
    the config's code path reads (`check_read`); `cfg.sweep` must be empty."""
    if swept(cfg):
        raise ConfigError("give the points or cfg.sweep's grid, not both: the points are the sweep.")
    if not points:
        raise ConfigError("points is empty: give at least one {name: {'algo.KEY': value}}.")
    keys = list(next(iter(points.values())))
    for name, values in points.items():
        if list(values) != keys:
            raise ConfigError(f"point {name!r} sets {list(values)}, the first point {keys}: every point sets the "
                              "same keys (one program serves them).")
    for key in keys:
        check_key(cfg, key, [values[key] for values in points.values()], distinct=False)
    first = OmegaConf.to_container(cfg.algo, resolve=True) | {k.removeprefix("algo."): v
                                                             for k, v in next(iter(points.values())).items()}
    for key in keys:
        check_read(cfg, key, first)
    return _variants(cfg, points)


def _variants(cfg: DictConfig, points: dict[str, dict]) -> list[Variant]:
    """The Variant of each named point: `cfg` with its values set and `sweep: {}`, range-checked."""
    out = []
    for name, values in points.items():
        variant = copy.deepcopy(cfg)
        variant.sweep = {}
        for key, value in values.items():
            OmegaConf.update(variant, key, value)
        if cfg.get("resume"):  # each variant continues its own run of the old sweep
            variant.resume = str(Path(cfg.resume) / name)
        try:
            check_values(variant)
        except ConfigError as err:
            raise ConfigError(f"sweep variant {name}: {err}") from None
        out.append(Variant(name, values, variant))
    return out


def is_sweep_dir(path: str | Path) -> bool:
    return (Path(path) / SWEEP_CONFIG).is_file()


def common_checkpoint(run_dirs: list[str | Path]) -> tuple[int, list[Path]]:
    """The latest env step at which every run has an intact checkpoint, and those checkpoints.

    A sweep saves its variants one after another, so a crash mid-save can leave the
    last variants one checkpoint behind: the sweep continues from the step they share.
    """
    intact = [checkpoint.intact(d) for d in run_dirs]
    common = set.intersection(*(set(found) for found in intact)) if intact else set()
    if not common:
        steps = "; ".join(f"{Path(d).name}: {sorted(found) or 'none'}" for d, found in zip(run_dirs, intact))
        raise ConfigError(f"resume: the variants of the sweep have no intact checkpoint at a common step ({steps}).")
    step = max(common)
    return step, [found[step] for found in intact]
