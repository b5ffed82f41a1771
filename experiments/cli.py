"""What every command line of possjax (experiments.run, reproduce, reproduce_job) does before its work."""

from __future__ import annotations

import logging
import os


def quiet_libraries() -> None:
    """Only warnings from the libraries: JAX logs its backend probing at INFO, orbax (through absl) every step of
    a save and each thread's failure, and MJX its device on the root logger."""
    from absl import logging as absl_logging

    logging.getLogger("jax").setLevel(logging.WARNING)
    absl_logging.set_verbosity(absl_logging.FATAL)
    logging.getLogger().setLevel(logging.WARNING)


def use_compile_cache(path: str | None) -> None:
    """XLA's persistent compilation cache in `path` (None: off), so a rerun or resume skips the compile (minutes
    for MJX programs). The default, `compile_cache` of experiments/conf/config.yaml, is the CLI's and reproduce's."""
    if path:
        import jax

        jax.config.update("jax_compilation_cache_dir", os.path.expanduser(str(path)))
