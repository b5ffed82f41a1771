"""Command line: `python -m experiments.run env=cartpole algo=dqn [key=value ...]` in the checkout;
installed, `possjax-run ...` or `python -m possjax.experiments.run ...` from any folder.

Hydra builds the config from experiments/conf/ and the overrides; the run writes
into Hydra's run directory (outputs/<env>-<algo>/<time>/). `resume=RUN_DIR`
continues an earlier run from its latest checkpoint into a new directory.
"""

from __future__ import annotations

import os
import sys

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig


@hydra.main(config_path="conf", config_name="config", version_base=None)
def main(cfg: DictConfig) -> None:
    import logging

    import jax
    from absl import logging as absl_logging

    logging.getLogger("jax").setLevel(logging.WARNING)  # JAX logs its backend probing at INFO,
    absl_logging.set_verbosity(absl_logging.WARNING)  # orbax every step of every save,
    logging.getLogger().setLevel(logging.WARNING)  # and MJX its device on the root logger

    from possjax import ConfigError, TrainingDiverged, compose_config, train
    from possjax.devices import prepare_cpu

    prepare_cpu(cfg.num_seeds)  # before JAX's first computation
    if cfg.get("compile_cache"):  # MJX programs take minutes to compile: compile each config once
        jax.config.update("jax_compilation_cache_dir", os.path.expanduser(str(cfg.compile_cache)))
    run_dir = HydraConfig.get().runtime.output_dir
    try:
        if cfg.resume:
            cfg = compose_config(list(HydraConfig.get().overrides.task))
        result = train(jax.random.PRNGKey(cfg.seed), cfg, run_dir=run_dir)
    except (ConfigError, TrainingDiverged) as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)
    s = result.summary
    returns = ", ".join(f"{r:.1f}" for r in s["mean_return_last_20_episodes"])
    print(f"{s['env']}/{s['algo']}: mean return of the last 20 episodes per seed: {returns}; "
          f"{s['env_steps_per_second']:,.0f} env-steps/s after {s['compile_seconds']:.1f} s of compile. "
          f"Run directory: {run_dir}")


if __name__ == "__main__":
    main()
