"""possjax: possibilistic reinforcement learning in JAX.

    import jax, possjax
    cfg = possjax.compose_config(["env=cartpole", "algo=dqn", "total_steps=50000"])
    result = possjax.train(jax.random.PRNGKey(cfg.seed), cfg, run_dir="outputs/my_run")
"""

from possjax.agents.base import ConfigError
from possjax.config import compose_config
from possjax.train import TrainingDiverged, TrainResult, train

__all__ = ["ConfigError", "TrainResult", "TrainingDiverged", "compose_config", "train"]
