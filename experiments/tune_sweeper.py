"""The tuner's search through Hydra's Optuna sweeper, one Hydra job per trial: the comparison of
docs/guides/tuning.md.

    python -m experiments.tune_sweeper --multirun hydra/sweeper=optuna hydra.sweeper.n_trials=64 \\
        hydra.sweeper.direction=maximize hydra.sweeper.sampler.seed=0 \\
        'hydra.sweeper.params.algo.lr=tag(log, interval(1e-4, 3e-3))' ... env=cartpole algo=dqn num_seeds=2 ...

Each job trains its config (`possjax.train`, into the job's directory) and returns the score that
`python -m experiments.tune` gives a trial (`objective=eval:0.1`, `possjax.experiments.tune.score`).
The sweeper (`pip install hydra-optuna-sweeper`) needs optuna < 3, so it cannot share an environment with
the tuner's optuna 5: it is run from an environment of its own.
"""

from __future__ import annotations

from pathlib import Path

import hydra
from omegaconf import DictConfig

from possjax.experiments import conf as _conf  # noqa: F401  (registers the experiments' config groups)


@hydra.main(config_path="conf", config_name="config", version_base=None)
def main(cfg: DictConfig) -> float:
    from hydra.core.hydra_config import HydraConfig

    from possjax import train
    from possjax.experiments import cli
    from possjax.experiments.tune import DEFAULT_OBJECTIVE, score

    cli.quiet_libraries()
    cli.use_compile_cache(cfg.get("compile_cache"))
    run_dir = HydraConfig.get().runtime.output_dir
    train(None, cfg, run_dir=run_dir, progress=False)  # as experiments.run trains a job
    return score(Path(run_dir), cfg, DEFAULT_OBJECTIVE)  # the tuner's default, objective=eval:0.1


if __name__ == "__main__":
    main()
