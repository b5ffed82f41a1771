"""Building and checking run configs. The CLI and `train` share this one path."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

from omegaconf import DictConfig, OmegaConf

from possjax import envs
from possjax import agents
from possjax import loggers
from possjax import experiments  # the package of experiments/conf/
from possjax.agents.base import ConfigError
from possjax.sweep import SWEEP_CONFIG, hydra_override

CONFIG_DIR = Path(experiments.__file__).resolve().parent / "conf"
PROTOCOLS = ("paper", "thesis_code")  # experiments/conf/protocol/

# Keys a resumed run may change; everything else must match the run it continues. (`logger` is where the metrics
# also go, not what is computed: a resumed run may pick another.)
RESUMABLE_KEYS = {"total_steps", "total_episodes", "log_every", "eval_every", "eval_episodes", "checkpoint_every", "keep_checkpoints", "resume",
                  "compile_cache", "logger"}


def compose_config(overrides: Sequence[str] = ()) -> DictConfig:
    """The config the CLI builds from the same override strings, e.g. ["algo=pdqn", "total_steps=1000"].

    With "resume=RUN_DIR" the base is that run's saved config instead of the
    defaults (a sweep's directory: the sweep's), and the other overrides may only
    change the schedule keys. "sweep.algo.KEY=[values]" sets up a sweep (`possjax.sweep`).
    """
    resume = [o.split("=", 1)[1] for o in overrides if o.startswith("resume=")]
    if resume and resume[-1] not in ("", "null", "None"):
        return resume_config(resume[-1], [o for o in overrides if not o.startswith("resume=")])
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base=None):
        cfg = compose(config_name="config", overrides=[hydra_override(o) for o in overrides])
    OmegaConf.set_struct(cfg, False)
    cfg.pop("hydra", None)
    return cfg


def check_config(cfg: DictConfig):
    """Raise ConfigError for an env or algo that cannot run; returns (env, env_params, algo module).

    Values are range-checked before, by `possjax.validation.check_values` (train calls it first, before
    JAX starts); this checks what needs the env and algo modules: names, action spaces, choices.
    """
    try:
        env, env_params = envs.make(cfg.env.name, **envs.options(cfg.env))
    except ValueError as err:
        raise ConfigError(str(err)) from None
    protocol = cfg.get("protocol", {}).get("name", "paper")
    if protocol not in PROTOCOLS:
        raise ConfigError(f"protocol must be one of {', '.join(PROTOCOLS)}, got {protocol!r}.")
    algo = agents.get(cfg.algo.name)
    if hasattr(algo, "check"):
        algo.check(env.spec, OmegaConf.to_container(cfg.algo, resolve=True))
    loggers.check(cfg)
    return env, env_params, algo


def load_saved_config(run_dir: str) -> DictConfig:
    """A run directory's config.yaml, or a sweep directory's sweep.yaml."""
    path = Path(run_dir) / "config.yaml"
    if not Path(run_dir).is_dir():
        raise ConfigError(f"resume={run_dir}: no such directory.")
    if not path.is_file() and (Path(run_dir) / SWEEP_CONFIG).is_file():
        path = Path(run_dir) / SWEEP_CONFIG
    if not path.is_file():
        raise ConfigError(f"resume={run_dir} is not a possjax run directory: it has no config.yaml.")
    try:
        saved = OmegaConf.load(path)
        saved.env.name, saved.algo.name, saved.total_steps  # noqa: B018 - the keys every run has
    except Exception as err:  # noqa: BLE001 - any parse failure means the file is not ours
        raise ConfigError(f"resume={run_dir}: its config.yaml is not a possjax run config ({err}).") from None
    return saved


def resume_config(run_dir: str, overrides: Sequence[str] = ()) -> DictConfig:
    """The saved config of `run_dir` with schedule overrides applied and `resume` set."""
    cfg = load_saved_config(run_dir)
    OmegaConf.set_struct(cfg, False)
    # As in Hydra, a group choice (logger=...) comes before its keys' overrides (logger.project=...).
    for override in sorted(overrides, key=lambda o: o.split("=", 1)[0].lstrip("+") != "logger"):
        key, value = override.split("=", 1)
        key = key.lstrip("+")
        if key in ("env", "algo"):  # a group choice: must name the saved one
            if value != cfg[key].name:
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


def check_resumable(saved: DictConfig, cfg: DictConfig, run_dir: str) -> None:
    """A resumed run must be the same experiment: only schedule keys may differ."""
    strip = lambda c: {k: v for k, v in OmegaConf.to_container(c, resolve=True).items() if k not in RESUMABLE_KEYS}
    old, new = strip(saved), strip(cfg)
    if old != new:
        diff = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
        raise ConfigError(
            f"resume={run_dir} is a different experiment: {', '.join(diff)} differ "
            f"(saved {[old.get(k) for k in diff]}, requested {[new.get(k) for k in diff]}). "
            f"Only {', '.join(sorted(RESUMABLE_KEYS - {'resume'}))} may change on resume."
        )
