"""Where the seeds run: one XLA device per seed when the host allows it.

On CPU, XLA runs one program on one core and handles vmapped (batched) small
matmuls poorly: measured here, 3 vmapped DQN seeds on one CPU device ran slower
in total than a single seed. Splitting the host into one XLA CPU device per seed
and sharding the seed axis across them (vmap still runs inside each device) ran
2.5-3x faster. On an accelerator the seeds simply share its device(s).
"""

from __future__ import annotations

import jax
from jax.sharding import Mesh


def request_cpu_devices(n: int) -> None:
    """Ask for `n` CPU devices; only possible before JAX's first computation."""
    from jax._src import xla_bridge

    if not xla_bridge.backends_are_initialized():
        jax.config.update("jax_num_cpu_devices", int(n))


def seed_mesh(num_seeds: int) -> Mesh:
    """A 1-D mesh named "seed" over the largest device count dividing `num_seeds`."""
    devices = jax.devices()
    count = max(d for d in range(1, min(len(devices), num_seeds) + 1) if num_seeds % d == 0)
    return Mesh(devices[:count], ("seed",))
