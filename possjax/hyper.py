"""The typed config of an algorithm: one frozen dataclass per algo, next to its agent.

Each field is one hyperparameter, declared once with `hyper(default, rule, traced=..., doc=...)`:

* its default (the value `possjax/conf/algo/<name>.yaml` holds: that file is generated from the
  dataclass, `python -m possjax.agents`, and tests/test_validation.py fails until it is regenerated);
* its rule (`possjax.rules`' `Integer`, `Real`, `Text`, `Flag`, or `Choice` for a code path), which
  `possjax.validation.check_values` applies to `algo.<key>`;
* whether it is traced, an input of the compiled program (one value per lane, sweepable: `possjax.sweep`;
  int32 for an `Integer` rule, else float32), or static (it shapes the program or picks its code path);
* a short doc string, the comment of its line in the yaml file.

An algo module declares its config class with `@config` (a frozen dataclass whose traced fields are pytree
leaves) and its `make(spec, cfg)` reads `cfg.key` from an instance of it: the loop builds that instance once
from the run's config (`typed`), every key at its default where the run's config lacks it, and one lane's
instance holds that lane's traced values (`dataclasses.replace`), so configs also stack and vmap like any pytree.
"""

from __future__ import annotations

import dataclasses
import inspect

import jax

from possjax.rules import Integer
from possjax.types import ConfigError

_MISSING = object()


def hyper(default, rule, traced: bool = False, doc: str = ""):
    """A field of an algo's config dataclass (see the module docstring)."""
    return dataclasses.field(default=default, metadata={"rule": rule, "traced": traced, "doc": doc})


def config(cls):
    """An algo's typed config class: a frozen dataclass, registered as a pytree whose leaves are its traced fields
    (`jax.tree_util.register_dataclass`; the static fields are its treedef's, so they shape the program)."""
    cls = dataclasses.dataclass(frozen=True)(cls)
    declared = fields(cls)
    data = [name for name, f in declared.items() if f.metadata.get("traced", False)]  # a field without hyper(): static
    jax.tree_util.register_dataclass(cls, data_fields=data, meta_fields=[n for n in declared if n not in data])
    return cls


def typed(configs: dict, cfg):
    """The typed config an agent reads: an instance of a config class as it is; a plain dict (an `algo` node,
    maybe partial: a run directory's saved one) as an instance of `configs[cfg["name"]]`, each missing key at its
    default. `configs`: the algo module's CONFIGS."""
    if not isinstance(cfg, dict):
        return cfg
    config_class = configs[cfg["name"]]
    unknown = sorted(set(cfg) - set(fields(config_class)) - {"name"})
    if unknown:
        raise ConfigError(f"algo={cfg['name']} has no key {unknown[0]!r} (its keys: {', '.join(fields(config_class))}).")
    return config_class(**{k: v for k, v in cfg.items() if k != "name"})


def hyper_default(config_class, key: str, default):
    """`key`'s field of `config_class` with another default (its rule, doc and tracing kept): for an algo whose
    config is another's with other defaults (e.g. `boot_dqn`'s of `ensemble`)."""
    return dataclasses.field(default=default, metadata=fields(config_class)[key].metadata)


def fields(config_class) -> dict[str, dataclasses.Field]:
    """The hyperparameters of a config dataclass, in their order (the yaml file's)."""
    return {f.name: f for f in dataclasses.fields(config_class)}


def defaults(config_class) -> dict:
    return {name: f.default for name, f in fields(config_class).items()}


def rules(config_class) -> dict:
    return {name: f.metadata["rule"] for name, f in fields(config_class).items()}


def traced(config_class) -> dict[str, str]:
    """{key: "int32" or "float32"} of the program inputs."""
    return {name: "int32" if isinstance(f.metadata["rule"], Integer) else "float32"
            for name, f in fields(config_class).items() if f.metadata["traced"]}


def complete(config_class, cfg: dict) -> dict:
    """`cfg` (the plain dict of an `algo` config, maybe partial) with every missing key at its default."""
    return {**defaults(config_class), **cfg}


def as_dict(config, **overrides) -> dict:
    """The plain dict an agent's `make` takes, e.g. `as_dict(DDPGConfig, layers=2)` (or of an instance):
    the defaults with `overrides`, and "name"."""
    instance = config(**overrides) if isinstance(config, type) else dataclasses.replace(config, **overrides)
    return {"name": instance.name, **dataclasses.asdict(instance)}


# ---------------------------------------------------------------- the yaml files, generated


def _scalar(value) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        text = repr(value)
        if "e" in text and "." not in text.split("e")[0]:  # YAML reads 1e-05 as a string: 1.0e-05
            mantissa, exponent = text.split("e")
            text = f"{mantissa}.0e{exponent}"
        return text
    return str(value)


def yaml_text(name: str, config_class) -> str:
    """The text of possjax/conf/algo/<name>.yaml: the defaults, each line commented with its doc."""
    lines = ["# GENERATED from " + f"{config_class.__module__}.{config_class.__name__}"
             + " by `python -m possjax.agents`: edit the dataclass, not this file."]
    lines += [f"# {line}".rstrip() for line in inspect.cleandoc(config_class.__doc__ or "").splitlines()]
    entries = [("name", name, "")] + [(k, _scalar(f.default), ("[sweepable] " if f.metadata["traced"] else "")
                                       + f.metadata["doc"]) for k, f in fields(config_class).items()]
    width = max(len(f"{k}: {v}") for k, v, _ in entries) + 2
    for key, value, doc in entries:
        line = f"{key}: {value}"
        lines.append(f"{line:{width}s}# {doc}".rstrip() if doc else line)
    return "\n".join(lines) + "\n"
