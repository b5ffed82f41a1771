"""One run of `experiments.reproduce` as a Hydra job, for `experiments.reproduce FIGURE hydra/launcher=NAME ...`.

reproduce writes <out>/launches/<time>/jobs.json (one entry per run its figures still need) and starts
`python -m possjax.experiments.reproduce_job --multirun jobs=... job=range(N)` with the chosen launcher; each job
is `reproduce.ensure_run` for its entry, so a run is reused, resumed or started exactly as without a launcher,
in the same <out>/runs[_<protocol>]/<env>/<variant>/attempt_<n>/ directory.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import hydra
from omegaconf import DictConfig

from possjax.experiments import launchers

launchers.register()  # before Hydra composes: possjax's launcher defaults


@hydra.main(config_path="conf", config_name="reproduce_job", version_base=None)
def main(cfg: DictConfig) -> None:
    import logging

    import jax
    from absl import logging as absl_logging

    from possjax.devices import prepare_cpu
    from possjax.experiments import reproduce

    logging.getLogger("jax").setLevel(logging.WARNING)
    absl_logging.set_verbosity(absl_logging.WARNING)
    logging.getLogger().setLevel(logging.WARNING)
    prepare_cpu(cfg.num_seeds)  # before JAX's first computation
    if cfg.compile_cache:
        jax.config.update("jax_compilation_cache_dir", os.path.expanduser(str(cfg.compile_cache)))
    spec = json.loads(Path(cfg.jobs).read_text())[cfg.job]
    variant = reproduce.Variant(spec["label"], tuple(spec["overrides"]))
    reproduce.ensure_run(Path(spec["out"]), spec["env"], variant, spec["episodes"], log=lambda m: print(m, flush=True),
                         protocol=spec.get("protocol", "paper"), extra=tuple(spec["extra"]),
                         seeds=spec.get("seeds", reproduce.THESIS_SEEDS))


if __name__ == "__main__":
    main()
