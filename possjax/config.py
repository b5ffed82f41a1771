"""Building and checking run configs. The CLI and `train` share this one path."""

from __future__ import annotations

import functools
import hashlib
import json
from pathlib import Path
from typing import Sequence

from omegaconf import DictConfig, OmegaConf

from possjax import agents, conf, envs, loggers, pairings, videos
from possjax.types import ConfigError, PairingError
from possjax.sweep import SWEEP_CONFIG, hydra_override

CONFIG_DIR = conf.DIR  # the library's config defaults (an application's groups are added there: possjax.conf)

# Keys a resumed run may change; everything else must match the run it continues. (`logger` and `eval_video` are
# where the metrics also go and what is shown of them, not what is computed: a resumed run may pick others.)
RESUMABLE_KEYS = {"total_steps", "total_episodes", "log_every", "eval_every", "eval_episodes", "checkpoint_every", "keep_checkpoints", "resume",
                  "compile_cache", "logger", "eval_video"}


def compose_config(overrides: Sequence[str] = ()) -> DictConfig:
    """The config the CLI builds from the same override strings, e.g. ["algo=pdqn", "total_steps=1000"].

    With "resume=RUN_DIR" the base is that run's saved config instead of the
    defaults (a sweep's directory: the sweep's), and the other overrides may only
    change the schedule keys. "sweep.algo.KEY=[values]" sets up a sweep (`possjax.sweep`).
    "env=gymnax/<id>", "env=brax/<name>", "env=package.module:function" and names registered in
    code need no file of their own (`expand_env_choice`).
    """
    resume = [o.split("=", 1)[1] for o in overrides if o.startswith("resume=")]
    if resume and resume[-1] not in ("", "null", "None"):
        return resume_config(resume[-1], [o for o in overrides if not o.startswith("resume=")])
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    overrides = expand_env_choice(overrides)
    folder, name = conf.primary()
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(folder), version_base=None):
        cfg = compose(config_name=name, overrides=[hydra_override(o) for o in overrides])
    OmegaConf.set_struct(cfg, False)
    cfg.pop("hydra", None)
    return cfg


# possjax/conf/env/ files that stand for a kind of env name, not for one env: each holds the keys of every env
# of its kind, and `env.name` says which (`expand_env_choice`).
ENV_KIND_FILES = {"gymnax": "gymnax", "brax": "brax", "function": "factory", "registered": "factory"}
# Kinds whose further keys are the constructor's keyword arguments (`env.size=10` for gymnax/DeepSea-bsuite):
# `envs.make` refuses one the constructor does not take, naming the env.
OPEN_ENV_FILES = ("gymnax", "factory")


def run_folder_name(env_cfg, algo: str) -> str:
    """`<env>-<algo>`, the CLI's run folder name (`hydra.run.dir`): one path part, so `/` and `:` of gymnax/<id>,
    brax/<name> and package.module:function become `-`, and the env options set away from their file's defaults
    are named in it, as are the constructor arguments of a gymnax or factory env (`deep_sea-size20-dqn`,
    `gymnax-DeepSea-bsuite-size10-dqn`)."""
    name = str(env_cfg["name"])
    parts = [name.replace("/", "-").replace(":", "-")]
    kind = env_file(name)
    defaults = env_file_defaults(kind) if kind else {}
    parts += [f"{k}{v}" for k, v in sorted(dict(env_cfg).items())
              if k != "name" and (kind in OPEN_ENV_FILES and k not in defaults or k in defaults and v != defaults[k])]
    return "-".join([*parts, str(algo)])


@functools.lru_cache(maxsize=None)
def env_file_defaults(stem: str) -> dict:
    """The keys and default values of possjax/conf/env/<stem>.yaml (read once per process)."""
    return OmegaConf.to_container(OmegaConf.load(CONFIG_DIR / "env" / f"{stem}.yaml"))


if not OmegaConf.has_resolver("possjax.run_folder"):  # a command line's hydra.run.dir
    OmegaConf.register_new_resolver("possjax.run_folder", run_folder_name)


def env_file(name: str) -> str | None:
    """The possjax/conf/env/ file (its stem) with the keys of env `name`: its own, else its kind's (gymnax,
    brax, and `factory` for package.module:function and names registered in code); None for a name possjax
    cannot make."""
    if name not in ENV_KIND_FILES.values() and (CONFIG_DIR / "env" / f"{name}.yaml").is_file():
        return name
    kind = envs.kind(name)
    return ENV_KIND_FILES.get(kind) if kind else None


def env_choices() -> list[str]:
    """The envs with a file of their own: what `env=` lists when it names no env."""
    kinds = set(ENV_KIND_FILES.values())
    return sorted(p.stem for p in (CONFIG_DIR / "env").glob("*.yaml") if p.stem not in kinds)


def unknown_env(name: str) -> str:
    return (f"env={name} is not an environment; choose one of {', '.join(env_choices())}, or name one by "
            f"{envs.other_forms()}.")


def expand_env_choice(overrides: Sequence[str]) -> list[str]:
    """The overrides with `env=NAME` spelt as Hydra composes it where NAME has no file of its own:
    `env=<its kind's file>` and `env.name=NAME` (raises ConfigError for a name possjax cannot make).

    Hydra's env group needs a file per choice, and gymnax/<id>, brax/<name>, package.module:function and names
    registered in code are open-ended: their kinds' files (possjax/conf/env/gymnax.yaml, brax.yaml,
    factory.yaml, `ENV_KIND_FILES`) hold their keys, env.name which env it is. A --multirun sweep `env=a,b` is
    spelt the same way when its names share a file. Idempotent: `env=gymnax env.name=gymnax/Acrobot-v1` stays.
    """
    from hydra.core.override_parser.overrides_parser import OverridesParser

    out, kinds, open_file = [], set(ENV_KIND_FILES.values()), None
    names_given = any(o.startswith("env.name=") for o in overrides)
    for override in overrides:
        if not override.startswith("env="):
            out.append(override)
            continue
        value = OverridesParser.create().parse_override(override).value()
        names = value.list if hasattr(value, "list") else [value] if isinstance(value, str) else None
        if names is None:  # glob(...) or range(...): Hydra expands those over the files
            out.append(override)
            continue
        bare = [n for n in names if n in kinds]
        if bare and not names_given:
            raise ConfigError(f"env={bare[0]} stands for a kind of env, not one: name it as "
                              f"{envs.other_forms()}.")
        files = [n if n in kinds else env_file(n) for n in names]
        if None in files:
            raise ConfigError(unknown_env(names[files.index(None)]))
        if all(f == n for f, n in zip(files, names)):
            out.append(override)  # each has its own file
        elif len(set(files)) == 1:
            out += [f"env={files[0]}", f"env.name={override.partition('=')[2]}"]
            open_file = files[0] if files[0] in OPEN_ENV_FILES else open_file
        else:
            raise ConfigError(f"a sweep over env= takes names of one kind ({', '.join(names)} are of several): run "
                              "one sweep per kind.")
    if open_file:  # env.KEY=V: a constructor argument, which its kind's file cannot list, is added
        listed = set(env_file_defaults(open_file))
        out = [f"+{o}" if o.startswith("env.") and o.partition("=")[0][4:] not in listed else o for o in out]
    return out


def check_config(cfg: DictConfig):
    """Raise ConfigError for an env or algo that cannot run; returns (env, env_params, algo module).

    Values are range-checked before, by `possjax.validation.check_values` (train calls it first, before
    JAX starts); this checks what needs the env and algo modules: names, action spaces, choices.
    """
    try:
        env, env_params = envs.make(cfg.env.name, **envs.options(cfg.env))
    except ValueError as err:
        raise ConfigError(str(err)) from None
    algo = agents.get(cfg.algo.name)
    if hasattr(algo, "check"):
        try:
            algo.check(env.spec, agents.algo_config(cfg))
        except PairingError as err:
            raise ConfigError(f"{err} {pairings.pairs_that_work(cfg.algo.name, env.spec)}") from None
    loggers.check(cfg)
    videos.check(cfg, env)
    return env, env_params, algo


def load_saved_config(run_dir: str, what: str = "resume") -> DictConfig:
    """A run directory's config.yaml, or a sweep directory's sweep.yaml (`what` names the directory in errors:
    as the `resume=` target, or as the run directory a run was started into)."""
    name = f"resume={run_dir}" if what == "resume" else f"{what} {run_dir}"
    path = Path(run_dir) / "config.yaml"
    if Path(run_dir).exists() and not Path(run_dir).is_dir():
        raise ConfigError(f"{name} is a file, not a run directory (one holding config.yaml and checkpoints/).")
    if not Path(run_dir).is_dir():
        raise ConfigError(f"{name}: no such directory.")
    if not path.is_file() and (Path(run_dir) / SWEEP_CONFIG).is_file():
        path = Path(run_dir) / SWEEP_CONFIG
    if not path.is_file():
        raise ConfigError(f"{name} is not a possjax run directory: it has no config.yaml.")
    try:
        saved = OmegaConf.load(path)
        saved.env.name, saved.algo.name, saved.total_steps  # noqa: B018 - the keys every run has
    except Exception as err:  # noqa: BLE001 - any parse failure means the file is not ours
        raise ConfigError(f"{name}: its {path.name} is not a possjax run config ({err}).") from None
    return saved


def resume_config(run_dir: str, overrides: Sequence[str] = ()) -> DictConfig:
    """The saved config of `run_dir` with schedule overrides applied and `resume` set."""
    cfg = load_saved_config(run_dir)
    OmegaConf.set_struct(cfg, False)
    # As in Hydra, a group choice (logger=...) comes before its keys' overrides (logger.project=...).
    for override in sorted(overrides, key=lambda o: o.split("=", 1)[0].lstrip("+") != "logger"):
        key, value = override.split("=", 1)
        key = key.lstrip("+")
        if key in ("env", "algo"):  # a group choice: must name the saved one (or the file of the saved env's kind)
            if value != cfg[key].name and not (key == "env" and value == env_file(cfg.env.name) != cfg.env.name):
                raise ConfigError(f"resume={run_dir} is an {key}={cfg[key].name} run; it cannot continue as {key}={value}.")
            continue
        if key == "logger":  # a group choice a resumed run may change: that logger's defaults
            cfg.logger = _logger_defaults(value)
            continue
        parsed = OmegaConf.from_dotlist([f"{key}={value}"])
        new_value = OmegaConf.select(parsed, key)
        if key.split(".")[0] in RESUMABLE_KEYS:
            OmegaConf.update(cfg, key, new_value)
        elif OmegaConf.select(cfg, key) != new_value:
            raise ConfigError(
                f"resume={run_dir}: {key} was {OmegaConf.select(cfg, key)!r} in that run; a resumed run cannot "
                f"change it to {new_value!r}. Only {', '.join(sorted(RESUMABLE_KEYS - {'resume'}))} may change."
            )
    cfg.resume = str(run_dir)
    return cfg


def _logger_defaults(name: str) -> DictConfig:
    path = CONFIG_DIR / "logger" / f"{name}.yaml"
    if not path.is_file():
        raise ConfigError(f"logger={name} is not a logger; choose one of {', '.join(loggers.NAMES)}.")
    return OmegaConf.load(path)


def experiment(cfg: DictConfig) -> dict:
    """What a run computes: its config without the keys a resumed run may change (`RESUMABLE_KEYS`)."""
    return {k: v for k, v in OmegaConf.to_container(cfg, resolve=True).items() if k not in RESUMABLE_KEYS}


def experiment_digest(cfg: DictConfig) -> str:
    """SHA-256 of `experiment(cfg)`, recorded in every checkpoint's meta.json."""
    return hashlib.sha256(json.dumps(experiment(cfg), sort_keys=True).encode()).hexdigest()


def _flat(tree: dict, prefix: str = "") -> dict:
    out = {}
    for key, value in tree.items():
        if isinstance(value, dict) and value:
            out.update(_flat(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def differing_keys(old: dict, new: dict) -> dict[str, tuple]:
    """{dotted key: (old value, new value)} of every leaf where two config trees differ."""
    old, new = _flat(old), _flat(new)
    missing = object()
    return {k: (old.get(k), new.get(k)) for k in sorted(set(old) | set(new))
            if old.get(k, missing) != new.get(k, missing)}


def check_record(cfg: DictConfig, meta: dict, path: Path) -> None:
    """Refuse a checkpoint whose recorded config is not `cfg` (its config.yaml was edited after the save).

    Checkpoints written before the record existed carry none and are taken as they are.
    """
    recorded = meta.get("config")
    if recorded is None or meta.get("config_sha256") == experiment_digest(cfg):
        return
    diff = differing_keys(recorded, experiment(cfg))
    shown = ", ".join(f"{k}: {a!r} -> {b!r}" for k, (a, b) in list(diff.items())[:4])
    raise ConfigError(f"checkpoint {path} was trained with another config than its run's config.yaml says "
                      f"({shown or 'the record does not match'}): the file was changed after the run. Restore it, "
                      "or start a new run with the new values.")


def check_known_keys(cfg: DictConfig) -> None:
    """Refuse keys that no config file defines (`+algo.typo=3` would otherwise be silently unused).

    A group whose choice has no file (an env registered in code or made by package.module:function, whose keys are
    its factory's arguments, or a name that check_config then refuses) has its keys taken as they are; a gymnax/ or
    brax/ env has those of its kind's file (`env_file`).
    """
    choices = {group: str(OmegaConf.select(cfg, f"{group}.name", default="")) for group in groups()}
    with_file = tuple((g, name) for g, name in choices.items() if _has_file(g, name))
    known = _known_keys(with_file)
    given = _flat({k: v for k, v in OmegaConf.to_container(cfg, resolve=True).items() if k not in ("sweep", "hydra")})
    unchecked = tuple(f"{g}." for g in choices if (g, choices[g]) not in with_file)
    unknown = sorted(k for k in given if k not in known and not k.startswith(unchecked))
    if unknown:
        group, _, _ = unknown[0].rpartition(".")
        siblings = sorted(k.removeprefix(f"{group}.") for k in known if k.rpartition(".")[0] == group)
        where = f" of {group}={OmegaConf.select(cfg, f'{group}.name')}" if OmegaConf.select(cfg, f"{group}.name") else ""
        raise ConfigError(f"{unknown[0]} is not a config key{where}, so it would be ignored (a typo?); the keys "
                          f"there: {', '.join(siblings)}.")


def _has_file(group: str, name: str) -> bool:
    """Whether a config file (the library's or an application's, `possjax.conf`) defines every key of this group
    choice."""
    if group == "env":
        return env_file(name) not in (None, *OPEN_ENV_FILES)
    return name in group_choices(group)


def group_choices(group: str) -> list[str]:
    """The choices of a config group: its files' stems, in the library's folder and an application's."""
    return sorted({p.stem for folder in conf.folders() for p in (folder / group).glob("*.yaml")})


def groups() -> dict[str, str]:
    """The config groups a run config picks from (the library's, and any of an application's with a name of one
    choice: `protocol.name`), each with what one choice is called."""
    added = {key.split(".")[0]: key.split(".")[0] for key in conf.app_rules() if key.endswith(".name")}
    return {"env": "environment", "algo": "algorithm", "logger": "logger", **added}


@functools.lru_cache(maxsize=64)
def _known_keys(choices: tuple[tuple[str, str], ...]) -> frozenset[str]:
    """Every key the config files define for these group choices (the other groups at their defaults)."""
    reference = compose_config([f"{group}={name}" for group, name in choices])
    return frozenset(_flat(OmegaConf.to_container(reference, resolve=True)))


def check_resumable(saved: DictConfig, cfg: DictConfig, run_dir: str) -> None:
    """A resumed run must be the same experiment: only schedule keys may differ."""
    old, new = experiment(saved), experiment(cfg)
    if old != new:
        diff = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
        raise ConfigError(
            f"resume={run_dir} is a different experiment: {', '.join(diff)} differ "
            f"(saved {[old.get(k) for k in diff]}, requested {[new.get(k) for k in diff]}). "
            f"Only {', '.join(sorted(RESUMABLE_KEYS - {'resume'}))} may change on resume."
        )
