"""Will the run fit in memory? Checked before anything of its size is made, compiled or written.

Without a check, a run that does not fit is found out by the kernel: `algo.buffer_size=1000000000`
grows to 17 GB in half a minute and is killed, with no message. Two checks refuse it
in one line instead:

- `check_state`, from the shapes of the training state alone (`jax.eval_shape`: replay
  buffers, networks, optimiser states of every lane; nothing is allocated): the state
  is held three times at once, as the chunk program's input and output and as the host
  copy a checkpoint writes;
- `check_program`, from the compiled chunk program's own memory analysis (its inputs,
  outputs and temporaries), before the run directory is claimed.

Both compare with the memory available now: the host's (`MemAvailable`, and the
cgroup's limit, which is what a Slurm job gets) on CPU; the device's on an accelerator.
"""

from __future__ import annotations

import math
from pathlib import Path

import jax

from possjax.types import ConfigError


def nbytes(tree) -> int:
    """Bytes of a tree of arrays or ShapeDtypeStructs."""
    return sum(math.prod(x.shape) * x.dtype.itemsize for x in jax.tree.leaves(tree))


def _read(path: str) -> str | None:
    try:
        return Path(path).read_text().strip()
    except OSError:
        return None


def host_available() -> int | None:
    """Bytes this process can still take: MemAvailable, capped by its cgroup's limit (v2 or v1); None if unknown."""
    candidates = []
    meminfo = _read("/proc/meminfo")
    if meminfo:
        for line in meminfo.splitlines():
            if line.startswith("MemAvailable:"):
                candidates.append(int(line.split()[1]) * 1024)
    for limit_file, usage_file in (("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory.current"),
                                   ("/sys/fs/cgroup/memory/memory.limit_in_bytes",
                                    "/sys/fs/cgroup/memory/memory.usage_in_bytes")):
        limit, usage = _read(limit_file), _read(usage_file)
        if limit and usage and limit.isdigit() and usage.isdigit() and int(limit) < 1 << 60:
            candidates.append(int(limit) - int(usage))
    return min(candidates) if candidates else None


def device_available() -> int | None:
    """Free bytes on the first accelerator (None on CPU, whose memory is the host's, or if it does not say)."""
    device = jax.devices()[0]
    if device.platform == "cpu":
        return None
    stats = device.memory_stats() or {}
    if "bytes_limit" not in stats:
        return None
    return stats["bytes_limit"] - stats.get("bytes_in_use", 0)


def _gib(n: int) -> str:
    return f"{n / 2**30:.1f} GiB"


def _refuse_if_over(device_bytes: int, host_bytes: int, what: str) -> None:
    """Refuse if the device (on CPU: the host) cannot take `device_bytes`, or the host `host_bytes` more."""
    device = device_available()
    if device is None:  # CPU: the devices' memory is the host's
        host_bytes, device_bytes = host_bytes + device_bytes, 0
    for need, available, where in ((device_bytes, device, "the accelerator"), (host_bytes, host_available(), "this machine")):
        if available is not None and need > available:
            raise ConfigError(f"the run needs about {_gib(need)} ({what}) but {where} has {_gib(available)} "
                              "available; lower algo.buffer_size, algo.hidden, algo.batch_size or num_seeds.")


def check_state(state_shapes) -> None:
    """Refuse a run whose training state (all lanes) cannot be held three times: as the chunk program's input
    and output, and as the host copy a checkpoint writes."""
    state = nbytes(state_shapes)
    _refuse_if_over(2 * state, state, f"{_gib(state)} of training state, held 3 times")


def check_program(compiled, state_shapes, devices: int) -> None:
    """Refuse a run whose compiled chunk program (its analysis is of one of its `devices` shards), with a
    checkpoint's host copy of the state, does not fit."""
    try:
        stats = compiled.memory_analysis()
    except (AttributeError, NotImplementedError, jax.errors.JaxRuntimeError):
        return  # a backend that does not report it
    if stats is None:
        return
    program = devices * (stats.argument_size_in_bytes + stats.output_size_in_bytes + stats.temp_size_in_bytes
                         - stats.alias_size_in_bytes)
    state = nbytes(state_shapes)
    _refuse_if_over(program, state, f"the compiled program's {_gib(program)} and a checkpoint's {_gib(state)}")
