"""How possjax runs on CPU hosts: one XLA device per seed, and straight-line RNG.

On CPU, XLA runs one program on one core and handles vmapped (batched) small
matmuls poorly: measured here, 3 vmapped DQN seeds on one CPU device ran slower
in total than a single seed. Splitting the host into one XLA CPU device per seed
and sharding the seed axis across them (vmap still runs inside each device) ran
2.5-3x faster. On an accelerator the seeds simply share its device(s).
"""

from __future__ import annotations

import jax
from jax.sharding import Mesh


def prepare_cpu(num_seeds: int) -> None:
    """Ask for one CPU device per seed (only possible before JAX's first computation) and unroll threefry."""
    from jax._src import xla_bridge

    if not xla_bridge.backends_are_initialized():
        jax.config.update("jax_num_cpu_devices", int(num_seeds))
    unroll_threefry_on_cpu()


def unroll_threefry_on_cpu() -> None:
    """Lower JAX's threefry hash on CPU as straight-line code, as on every other platform.

    On CPU JAX emits each threefry call as a 5-trip while loop (smaller HLO). Our
    loops draw a few tiny random numbers every env step, and each draw then costs
    ~80 loop thunks: measured, 3-seed DQN on CartPole spent about a quarter of
    its time there. The unrolled form computes the same bits; with it that run
    went from ~500 to ~390 CPU-µs per iteration. If JAX's internals move, this does nothing.
    """
    try:
        from jax._src.interpreters import mlir
        from jax._src.random import threefry2x32 as threefry

        mlir.register_lowering(threefry.threefry2x32_p, threefry._threefry2x32_lowering_rule, platform="cpu")
    except (ImportError, AttributeError):
        pass


def seed_mesh(num_seeds: int) -> Mesh:
    """A 1-D mesh named "seed" over the largest device count dividing `num_seeds`."""
    devices = jax.devices()
    count = max(d for d in range(1, min(len(devices), num_seeds) + 1) if num_seeds % d == 0)
    return Mesh(devices[:count], ("seed",))
