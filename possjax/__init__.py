"""possjax: possibilistic reinforcement learning in JAX.

    import jax, possjax
    cfg = possjax.compose_config(["env=cartpole", "algo=dqn", "total_steps=50000"])
    result = possjax.train(jax.random.PRNGKey(cfg.seed), cfg, run_dir="outputs/my_run")
"""

from possjax.devices import DEFAULT_CPU_DEVICES, prepare_cpu

prepare_cpu(DEFAULT_CPU_DEVICES)  # before the user's first JAX computation: one CPU device per seed (possjax.devices)

from possjax.agents.base import ConfigError  # noqa: E402
from possjax.config import compose_config  # noqa: E402
from possjax.train import TrainingDiverged, TrainResult, train  # noqa: E402

__all__ = ["ConfigError", "TrainResult", "TrainingDiverged", "compose_config", "train"]
