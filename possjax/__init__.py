"""possjax: possibilistic reinforcement learning in JAX.

    import jax, possjax
    cfg = possjax.compose_config(["env=cartpole", "algo=dqn", "total_steps=50000"])
    result = possjax.train(jax.random.key(cfg.seed), cfg, run_dir="outputs/my_run")
    policy = possjax.load_policy("outputs/my_run", seed=0)      # policy(obs) -> greedy action
    possjax.export_policy("outputs/my_run", "my_run.policy")    # runs with jax alone
"""

import os as _os  # noqa: E402
import signal as _signal  # noqa: E402
import sys as _sys  # noqa: E402

# The installed possjax-run imports this package before any line of its own, for seconds (JAX, flax, ...): its stop
# signals are held from here, as experiments/run.py's first lines hold them under `python -m experiments.run`
# (which takes this record of the handlers there were before). Signal ends the process with one line, exit 75.
_STOP_SIGNALS_HELD: dict = {}


def _stopped_while_importing(signum, _frame) -> None:
    print(f"stopped by {_signal.Signals(signum).name} before training began, with nothing to save; the same command "
          "(as a requeued job is) starts the run again.", file=_sys.stderr, flush=True)
    _os._exit(75)  # possjax.preemption.PREEMPTED_EXIT_CODE


if _os.path.basename(_sys.argv[0]) == "possjax-run":
    for _sig in (_signal.SIGTERM, _signal.SIGUSR1, _signal.SIGUSR2):
        if _signal.getsignal(_sig) is not _signal.SIG_IGN:
            _STOP_SIGNALS_HELD[_sig] = _signal.signal(_sig, _stopped_while_importing)

from possjax.devices import DEFAULT_CPU_DEVICES, prepare_cpu  # noqa: E402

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

from possjax.types import ConfigError  # noqa: E402
from possjax.config import compose_config  # noqa: E402
from possjax.policy import Policy, load_policy  # noqa: E402
from possjax.policy_export import export_policy  # noqa: E402
from possjax.preemption import Preempted  # noqa: E402
from possjax.train import TrainingDiverged, TrainResult, train, train_sweep  # noqa: E402

__all__ = ["ConfigError", "Policy", "Preempted", "TrainResult", "TrainingDiverged", "compose_config", "export_policy",
           "load_policy", "train", "train_sweep"]
