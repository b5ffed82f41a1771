"""possjax: possibilistic reinforcement learning in JAX.

    import jax, possjax
    cfg = possjax.compose_config(["env=cartpole", "algo=dqn", "total_steps=50000"])
    result = possjax.train(jax.random.key(cfg.seed), cfg, run_dir="outputs/my_run")
    policy = possjax.load_policy("outputs/my_run", seed=0)      # policy(obs) -> greedy action
    possjax.export_policy("outputs/my_run", "my_run.policy")    # runs with jax alone
"""

from possjax.devices import DEFAULT_CPU_DEVICES, prepare_cpu

prepare_cpu(DEFAULT_CPU_DEVICES, strict=False)  # before the user's first JAX computation: one CPU device per seed (possjax.devices)

import importlib.util as _importlib_util  # noqa: E402
import sys as _sys  # noqa: E402
from pathlib import Path as _Path  # noqa: E402


def _map_checkout_folders() -> None:
    """In a checkout, `possjax.envs` and `possjax.experiments` are the envs/ and experiments/ folders
    beside this package (an installed wheel has them inside it: pyproject.toml's package-dir).

    Code imports them by these names only (tests/test_packaging.py checks): a bare `import envs` from the
    checkout's root would load the same files a second time, with a second env registry.
    """
    root = _Path(__file__).resolve().parent.parent
    for name in ("envs", "experiments"):
        init = root / name / "__init__.py"
        if (_Path(__path__[0]) / name).is_dir() or not (root / "pyproject.toml").is_file() or not init.is_file():
            continue  # installed, or not a checkout
        spec = _importlib_util.spec_from_file_location(f"{__name__}.{name}", init, submodule_search_locations=[str(init.parent)])
        module = _importlib_util.module_from_spec(spec)
        _sys.modules[spec.name] = module
        globals()[name] = module
        spec.loader.exec_module(module)


_map_checkout_folders()

from possjax.agents.base import ConfigError  # noqa: E402
from possjax.config import compose_config  # noqa: E402
from possjax.policy import Policy, load_policy  # noqa: E402
from possjax.policy_export import export_policy  # noqa: E402
from possjax.preemption import Preempted  # noqa: E402
from possjax.train import TrainingDiverged, TrainResult, train, train_sweep  # noqa: E402

__all__ = ["ConfigError", "Policy", "Preempted", "TrainResult", "TrainingDiverged", "compose_config", "export_policy",
           "load_policy", "train", "train_sweep"]
