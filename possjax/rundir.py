"""Claiming a run directory: one run at a time writes into it, and only into a fresh one.

The claim is an exclusive `flock` on `RUN_DIR/.lock`, held for the run's life and
released by the kernel when the process dies (kill -9 included), so a crashed
run never leaves a stale lock. Two runs started at once into the same directory
cannot both pass: the second finds the lock taken, or (once the first has
finished) the first run's files, and is refused before it writes anything.
"""

from __future__ import annotations

import fcntl
import os
from pathlib import Path

from possjax.types import ConfigError

LOCK = ".lock"
RUN_FILES = ("metrics.csv", "checkpoints", "summary.json", "sweep.yaml")  # their presence: it holds a run (or a sweep)


def holds_run(path: str | Path) -> list[str]:
    """The files that show `path` already holds a run (or a sweep); empty if it holds none."""
    return [name for name in RUN_FILES if (Path(path) / name).exists()]


def refuse_if_taken(path: str | Path) -> None:
    """Raise ConfigError if `path` already holds a run (checked again once it is locked)."""
    taken = holds_run(path)
    if taken:
        raise ConfigError(f"Run directory {path} already holds a run ({', '.join(taken)}); "
                          "choose a new directory (resume= reads the old one and writes a new one).")


class InUse(Exception):
    """The lock is held by another process, `holder` (its pid as it wrote it, or "unknown")."""

    def __init__(self, holder: str):
        super().__init__(holder)
        self.holder = holder


def hold(path: str | Path) -> int:
    """An exclusive `flock` on the file `path` (created if missing), with this process's pid written in it for the
    next one to name: its descriptor, whose closing (or the process's end) releases it. Raises `InUse`."""
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
        os.close(fd)
        raise InUse(holder) from None
    os.ftruncate(fd, 0)
    os.pwrite(fd, str(os.getpid()).encode(), 0)
    return fd


class RunDir:
    """An exclusively held run directory; `release()` (or process exit) gives it back. With `continuing`, the
    directory may hold the run being continued in it (`possjax.train.unfinished_run` checked it is that run)."""

    def __init__(self, path: str | Path, continuing: bool = False):
        self.path = Path(path)
        try:
            self.path.mkdir(parents=True, exist_ok=True)
            self._fd = hold(self.path / LOCK)
        except OSError as err:
            raise ConfigError(f"Cannot create the run directory {self.path}: {err.strerror}.") from None
        except InUse as err:
            raise ConfigError(f"Run directory {self.path} is in use by another run (process {err.holder}); "
                              "choose another directory.") from None
        try:
            if not continuing:
                refuse_if_taken(self.path)
        except ConfigError:
            self.release()
            raise

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)  # closing the descriptor drops the flock
            self._fd = None
