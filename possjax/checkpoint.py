"""Saving and restoring the whole training pytree with orbax.

A checkpoint is `RUN_DIR/checkpoints/step_<N>/` holding every leaf of the
training state (params, target params, optimiser states, replay buffers, env
states, PRNG keys) plus `meta.json`, written last: a directory without it was
interrupted mid-save and is never resumed from.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import jax
import numpy as np
import orbax.checkpoint as ocp

from possjax.agents.base import ConfigError

META = "meta.json"


def checkpoint_dir(run_dir: str | Path) -> Path:
    return Path(run_dir) / "checkpoints"


def save(run_dir: str | Path, step: int, state: Any, meta: dict, keep: int) -> Path:
    """Write `state` as the checkpoint of env step `step`; keep only the latest `keep`."""
    path = checkpoint_dir(run_dir) / f"step_{step:010d}"
    leaves = {f"leaf_{i:05d}": np.asarray(x) for i, x in enumerate(jax.tree.leaves(jax.device_get(state)))}
    ocp.PyTreeCheckpointer().save(path.resolve() / "state", leaves, force=True)
    (path / META).write_text(json.dumps({"step": step, "num_leaves": len(leaves), **meta}, indent=1))
    for old in completed(run_dir)[:-keep]:
        shutil.rmtree(old[1], ignore_errors=True)
    return path


def completed(run_dir: str | Path) -> list[tuple[int, Path]]:
    """(step, path) of every fully written checkpoint, oldest first."""
    found = []
    for path in checkpoint_dir(run_dir).glob("step_*"):
        if (path / META).is_file():
            found.append((int(json.loads((path / META).read_text())["step"]), path))
    return sorted(found)


def latest(run_dir: str | Path) -> tuple[int, Path]:
    found = completed(run_dir)
    if not found:
        raise ConfigError(f"resume={run_dir}: the run has no completed checkpoint in {checkpoint_dir(run_dir)}.")
    return found[-1]


def restore(path: Path, template: Any) -> Any:
    """Load a checkpoint into the structure of `template`, checking every leaf's shape and dtype."""
    leaves, treedef = jax.tree.flatten(template)
    try:
        meta = json.loads((path / META).read_text())
        loaded = ocp.PyTreeCheckpointer().restore(path.resolve() / "state")
    except Exception as err:  # noqa: BLE001 - any failure to read means the checkpoint is unusable
        raise ConfigError(f"Checkpoint {path} is corrupt or unreadable: {type(err).__name__}: {err}") from None
    if meta.get("num_leaves") != len(leaves) or len(loaded) != len(leaves):
        raise ConfigError(f"Checkpoint {path} holds {len(loaded)} arrays but this config's state has {len(leaves)}.")
    restored = []
    for i, like in enumerate(leaves):
        value = np.asarray(loaded[f"leaf_{i:05d}"])
        if value.shape != np.shape(like) or value.dtype != np.asarray(like).dtype:
            raise ConfigError(
                f"Checkpoint {path} does not match this config: array {i} is {value.dtype}{list(value.shape)}, "
                f"expected {np.asarray(like).dtype}{list(np.shape(like))}."
            )
        restored.append(value)
    return jax.tree.unflatten(treedef, restored)
