"""One run of `experiments.reproduce` as a Hydra job, for `experiments.reproduce FIGURE hydra/launcher=NAME ...`.

reproduce writes <out>/launches/<time>/jobs.json (one entry per run its figures still need) and starts
`python -m possjax.experiments.reproduce_job --multirun jobs=... job=range(N)` with the chosen launcher; each job
is `reproduce.ensure_run` for its entry, so a run is reused, resumed or started exactly as without a launcher,
in the same <out>/runs[_<protocol>]/<env>/<config>/attempt_<n>/ directory.
"""

from __future__ import annotations

import json
from pathlib import Path

import hydra
from omegaconf import DictConfig

from possjax.experiments import launchers

launchers.register()  # before Hydra composes: possjax's launcher defaults


@hydra.main(config_path="conf", config_name="reproduce_job", version_base=None)
def main(cfg: DictConfig) -> None:
    from possjax.devices import prepare_cpu
    from possjax.experiments import cli, reproduce

    cli.quiet_libraries()
    prepare_cpu(cfg.num_seeds)  # before JAX's first computation
    cli.use_compile_cache(cfg.compile_cache)
    spec = json.loads(Path(cfg.jobs).read_text())[cfg.job]
    curve = reproduce.Curve(spec["label"], tuple(spec["overrides"]))
    reproduce.ensure_run(Path(spec["out"]), spec["env"], curve, spec["episodes"], log=lambda m: print(m, flush=True),
                         protocol=spec.get("protocol", "paper"), extra=tuple(spec["extra"]),
                         seeds=spec.get("seeds", reproduce.THESIS_SEEDS))


if __name__ == "__main__":
    main()
