"""possjax's defaults for Hydra's parallel and cluster launchers: `hydra/launcher=joblib`, `submitit_local`,
`submitit_slurm` (the hydra-joblib-launcher and hydra-submitit-launcher plugins, `pip install "possjax[launchers]"`).

experiments/launcher_defaults/<name>.yaml holds possjax's defaults (one job = one run with all its seeds, a CPU core
per seed, the cluster keys a user edits). Each plugin registers its config (schema and defaults) in Hydra's
ConfigStore as hydra/launcher/<name>; `register` stores it again under the same name with possjax's keys merged in,
so `hydra/launcher=<name>` gets them with the plugin's types and its other defaults. (The files are not in
experiments/conf/hydra/launcher/: a file there shadowing a ConfigStore entry of its name is "automatically matched"
against it, a deprecated Hydra behaviour that warns on every run.) The CLIs that launch jobs (experiments.run,
experiments.reproduce_job) call `register` at import, before Hydra composes.
"""

from __future__ import annotations

import importlib
import os
from pathlib import Path

DEFAULTS = Path(__file__).resolve().parent / "launcher_defaults"

PLUGINS = {  # hydra/launcher choice -> (plugin package, its config module, its schema)
    "joblib": ("hydra-joblib-launcher", "hydra_plugins.hydra_joblib_launcher.config", "JobLibLauncherConf"),
    "submitit_local": ("hydra-submitit-launcher", "hydra_plugins.hydra_submitit_launcher.config", "LocalQueueConf"),
    "submitit_slurm": ("hydra-submitit-launcher", "hydra_plugins.hydra_submitit_launcher.config", "SlurmQueueConf"),
}


def runs_per_host(num_seeds) -> int:
    """Runs of `num_seeds` seeds that fit this host's CPU cores at once (one core per seed), at least one."""
    return max(1, len(os.sched_getaffinity(0)) // int(num_seeds))


def register() -> None:
    """Store each installed plugin's launcher config with possjax's defaults merged in, and the resolver they use."""
    from hydra.core.config_store import ConfigStore
    from hydra.core.plugins import Plugins
    from omegaconf import OmegaConf

    Plugins.instance()  # Hydra's one scan of the plugins runs (re-runs) their modules, so it must come before our stores
    for name, (_, module, schema) in PLUGINS.items():
        try:
            node = OmegaConf.structured(getattr(importlib.import_module(module), schema))
        except ImportError:
            continue  # not installed: `missing_plugin` says so before Hydra would
        node = OmegaConf.merge(node, OmegaConf.load(DEFAULTS / f"{name}.yaml"))
        ConfigStore.instance().store(group="hydra/launcher", name=name, node=node, provider="possjax")
    if not OmegaConf.has_resolver("possjax.runs_per_host"):
        OmegaConf.register_new_resolver("possjax.runs_per_host", runs_per_host)


def missing_plugin(argv: list[str]) -> str | None:
    """The problem with a `hydra/launcher=NAME` in `argv` whose plugin is not installed, in one line (else None)."""
    for arg in argv:
        key, _, name = arg.partition("=")
        if key.lstrip("+~") == "hydra/launcher" and name in PLUGINS:
            package, module, _ = PLUGINS[name]
            try:
                importlib.import_module(module)
            except ImportError:
                return f"hydra/launcher={name} needs the {package} package: pip install \"possjax[launchers]\""
    return None
