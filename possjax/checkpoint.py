"""Saving and restoring the whole training pytree with orbax, with integrity checks.

A checkpoint is `RUN_DIR/checkpoints/step_<N>/` holding every leaf of the
training state (params, target params, optimiser states, replay buffers, env
states, PRNG keys) under `state/`, plus `meta.json`: its step and the SHA-256 of
every file under `state/`. `meta.json` is written last and atomically (temporary
file, then rename), so a checkpoint without a readable one was interrupted
mid-save and is never used. Before a checkpoint is used its files are hashed
again: a damaged one (disk error, a stray write) is skipped with a warning that
names it and the checkpoint used instead.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import logging
import os
import re
import shutil
import signal
import sys
import threading
import time
import warnings
from pathlib import Path
from typing import Any

import jax
import numpy as np
import orbax.checkpoint as ocp

from possjax.types import ConfigError

META = "meta.json"


class CheckpointWriteError(OSError):
    """A checkpoint could not be written (full disk, I/O error); the earlier ones are untouched."""


class CheckpointWarning(UserWarning):
    """A damaged checkpoint was skipped in favour of an older intact one."""


class CheckpointGone(ConfigError):
    """The checkpoint was removed while it was read: the run writing it rotated it away (`keep_checkpoints`).
    It is not damaged; the next newest one is read instead (`possjax.load_policy`)."""


def checkpoint_dir(run_dir: str | Path) -> Path:
    return Path(run_dir) / "checkpoints"


def save(run_dir: str | Path, step: int, state: Any, meta: dict, keep: int) -> Path:
    """Write `state` as the checkpoint of env step `step`; keep only the latest `keep`.

    If the save fails (e.g. a full disk) its partial directory is removed and
    the earlier checkpoints are left as they were; a Ctrl-C during the save takes
    effect once the checkpoint is complete.
    """
    path = checkpoint_dir(run_dir) / f"step_{step:010d}"
    leaves = {f"leaf_{i:05d}": np.asarray(x) for i, x in enumerate(jax.tree.leaves(jax.device_get(state)))}
    _check_space(run_dir, path, sum(x.nbytes for x in leaves.values()))
    _quiet_closed_loops()
    with _ctrl_c_after_the_save():
        try:
            ocp.PyTreeCheckpointer().save(path.resolve() / "state", leaves, force=True)
            record = {"step": step, "num_leaves": len(leaves), **meta, "sha256": _digests(path / "state")}
            _write_atomically(path / META, json.dumps(record, indent=1))
        except BaseException as err:
            shutil.rmtree(path, ignore_errors=True)
            if isinstance(err, OSError) or not isinstance(err, Exception):
                raise
            raise _write_error(path, err) from err
    for _, old in completed(run_dir)[:-keep]:
        shutil.rmtree(old, ignore_errors=True)
    return path


def _write_error(path: Path, err: Exception) -> CheckpointWriteError:
    """orbax's report of a failed write (a ValueError from its storage layer, naming its temporary files) as the
    OS error it carries, e.g. "No space left on device while writing checkpoint PATH"; else its first line."""
    text = str(err)
    code = re.search(r"os_error_code='?(\d+)", text)
    number = int(code.group(1)) if code else next(
        (n for n in (errno.ENOSPC, errno.EDQUOT, errno.EIO, errno.EROFS) if os.strerror(n) in text), None)
    if number is not None:
        return CheckpointWriteError(number, f"{os.strerror(number)} while writing checkpoint {path}", str(path))
    return CheckpointWriteError(f"could not write checkpoint {path}: {text.splitlines()[0] if text else type(err).__name__}")


def _quiet_closed_loops() -> None:
    """Drop the "RuntimeError: Event loop is closed" that orbax's writer threads leave after a failed save (one
    traceback per write still under way, through `sys.unraisablehook`, during the save and after it), so the one
    line about the failure stays the only one. Every other unraisable exception goes to the hook there was."""
    previous = sys.unraisablehook
    if getattr(previous, "possjax_closed_loops", False):
        return

    def hook(unraisable):
        if isinstance(unraisable.exc_value, RuntimeError) and str(unraisable.exc_value) == "Event loop is closed":
            return
        previous(unraisable)

    hook.possjax_closed_loops = True
    sys.unraisablehook = hook
    # The same failed writes, when their asyncio task or future is collected first: "Task (or Future) exception
    # was never retrieved", logged by asyncio with its traceback. Only those about orbax's files are dropped.
    logging.getLogger("asyncio").addFilter(
        lambda record: not ("exception was never retrieved" in str(record.msg) and "orbax" in record.getMessage()))


@contextlib.contextmanager
def _ctrl_c_after_the_save():
    """Hold a Ctrl-C (SIGINT) that arrives during a save until the checkpoint is complete.

    Interrupting orbax mid-write leaves its writer threads failing on a closed
    event loop (tracebacks on stderr) and loses the checkpoint being written.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught = []
    previous = signal.signal(signal.SIGINT, lambda *_: caught.append(True))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if caught:
        raise KeyboardInterrupt


def _check_space(run_dir, path: Path, nbytes: int) -> None:
    """Refuse to start a save that cannot fit: a write that fails halfway leaves orbax's threads failing noisily."""
    checkpoint_dir(run_dir).mkdir(parents=True, exist_ok=True)
    free = shutil.disk_usage(checkpoint_dir(run_dir)).free
    needed = int(nbytes * 1.05) + (64 << 10)  # the arrays, plus orbax's metadata and some slack
    if free < needed:
        raise CheckpointWriteError(errno.ENOSPC, f"No space left on device for checkpoint {path} "
                                   f"(needs about {needed >> 10} KiB, {free >> 10} KiB free)", str(path))


def _write_atomically(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _digests(state_dir: Path) -> dict[str, str]:
    return {f.relative_to(state_dir).as_posix(): _sha256(f) for f in sorted(state_dir.rglob("*")) if f.is_file()}


def read_meta(path: Path) -> dict | None:
    """The checkpoint's meta.json, or None if it is missing or unreadable (an incomplete checkpoint)."""
    try:
        meta = json.loads((path / META).read_text())
        int(meta["step"])
        return meta
    except (OSError, ValueError, KeyError, TypeError):
        return None


def completed(run_dir: str | Path) -> list[tuple[int, Path]]:
    """(step, path) of every checkpoint whose save finished (readable meta.json), oldest first."""
    found = []
    for path in checkpoint_dir(run_dir).glob("step_*"):
        meta = read_meta(path)
        if meta is not None:
            found.append((int(meta["step"]), path))
    return sorted(found)


def gone(path: Path, wait: float = 1.0) -> bool:
    """Whether the checkpoint `path` is no longer there, or is being removed (its meta.json or directory goes
    within `wait` seconds: `save` rotates old checkpoints away with rmtree, a matter of milliseconds)."""
    for _ in range(int(wait / 0.05) + 1):
        if not (path / META).is_file():
            return True
        time.sleep(0.05)
    return False


def damage(path: Path) -> str | None:
    """What is wrong with a completed checkpoint's files, or None if they are as saved.

    Checkpoints written before checksums were recorded have nothing to compare
    with and count as intact.
    """
    expected = (read_meta(path) or {}).get("sha256")
    if expected is None:
        return None
    try:
        actual = _digests(path / "state")
    except OSError as err:
        return f"its files cannot be read ({err.strerror})"
    missing = sorted(set(expected) - set(actual))
    if missing:
        return f"state/{missing[0]} is missing"
    changed = sorted(name for name in expected if actual[name] != expected[name])
    if changed:
        return f"state/{changed[0]} does not match its checksum"
    return None


def latest(run_dir: str | Path, what: str | None = None) -> tuple[int, Path]:
    """The newest intact checkpoint; warns for each newer damaged one skipped on the way (one removed while it
    was checked, as a run that is writing the directory rotates them away, is skipped without a word). `what`
    names the run in errors (default: as the `resume=` target)."""
    what = what or f"resume={run_dir}"
    found = completed(run_dir)
    if not found:
        raise ConfigError(f"{what}: the run has no completed checkpoint in {checkpoint_dir(run_dir)}.")
    skipped = []
    for step, path in reversed(found):
        problem = damage(path)
        if problem is not None and gone(path):
            continue
        if problem is None:
            for bad, why in skipped:
                warnings.warn(f"checkpoint {bad} is damaged ({why}); using the older intact checkpoint {path}.",
                              CheckpointWarning, stacklevel=2)
            return step, path
        skipped.append((path, problem))
    details = "; ".join(f"{p.name}: {why}" for p, why in skipped)
    raise ConfigError(f"{what}: every checkpoint of the run is damaged ({details}).")


def discard_after(run_dir: str | Path, step: int) -> None:
    """Remove the checkpoints (complete, damaged or cut short) past `step`, the step a run continued in place
    restarts from: it writes them again, and a stale one must never be taken for its own."""
    for path in checkpoint_dir(run_dir).glob("step_*"):
        meta = read_meta(path)
        number = int(meta["step"]) if meta else int(path.name[5:]) if path.name[5:].isdigit() else None
        if number is not None and number > step:
            shutil.rmtree(path, ignore_errors=True)


def intact(run_dir: str | Path) -> dict[int, Path]:
    """{step: path} of every completed checkpoint whose files are as saved."""
    return {step: path for step, path in completed(run_dir) if damage(path) is None}


def restore(path: Path, template: Any) -> Any:
    """Load a checkpoint into the structure of `template` (arrays or ShapeDtypeStructs), checking shapes and dtypes."""
    leaves, treedef = jax.tree.flatten(template)
    try:
        meta = read_meta(path)
        loaded = ocp.PyTreeCheckpointer().restore(path.resolve() / "state")
    except Exception as err:  # noqa: BLE001 - any failure to read means the checkpoint is unusable
        if gone(path):
            raise CheckpointGone(f"Checkpoint {path} was removed while it was read (the run writing it keeps only "
                                 "its latest checkpoints).") from None
        raise ConfigError(f"Checkpoint {path} is corrupt or unreadable: {type(err).__name__}: {err}") from None
    if meta is None and gone(path):
        raise CheckpointGone(f"Checkpoint {path} was removed while it was read.")
    if (meta or {}).get("num_leaves") != len(leaves) or len(loaded) != len(leaves):
        raise ConfigError(f"Checkpoint {path} holds {len(loaded)} arrays but this config's state has {len(leaves)}.")
    restored = []
    for i, like in enumerate(leaves):
        value = np.asarray(loaded[f"leaf_{i:05d}"])
        if value.shape != tuple(like.shape) or value.dtype != like.dtype:
            raise ConfigError(
                f"Checkpoint {path} does not match this config: array {i} is {value.dtype}{list(value.shape)}, "
                f"expected {like.dtype}{list(like.shape)}."
            )
        restored.append(value)
    return jax.tree.unflatten(treedef, restored)
