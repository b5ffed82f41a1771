"""A trained policy as a file that runs with JAX alone: `jax.export`'s serialized StableHLO, and a JSON beside it.

    possjax.export_policy("outputs/cartpole-dqn/<date-time>", "cartpole.policy", seed=0)

    # anywhere with jax (and flatbuffers, which jax's deserializer imports), no possjax:
    import jax, numpy as np
    policy = jax.export.deserialize(open("cartpole.policy", "rb").read())
    actions = policy.call(np.zeros((16, 4), np.float32))   # [B, *obs_shape] -> B actions

The artefact is `load_policy`'s `act` on a batch of any size (a symbolic batch dimension), the network's
weights inside it as constants, lowered for CPU and CUDA (run so far on CPU only). `<path>.json` says what it takes and gives
(observation shape and dtype, action space), and where it comes from (env, algo, seed, env step of the
checkpoint, the SHA-256 of the run's config as its checkpoint's meta.json records it, possjax's and JAX's
versions).
"""

from __future__ import annotations

import importlib.metadata
import json
from pathlib import Path

import jax

from possjax.policy import load_policy

PLATFORMS = ("cpu", "cuda")


def export_policy(run_dir: str | Path, path: str | Path, seed: int = 0) -> tuple[Path, Path]:
    """Write seed `seed`'s greedy policy from the run in `run_dir` (`load_policy`) to `path`, and its description
    to `<path>.json`; returns both paths."""
    policy = load_policy(run_dir, seed)
    (batch,) = jax.export.symbolic_shape("batch")
    observations = jax.ShapeDtypeStruct((batch, *policy.spec.obs_shape), policy.obs_dtype)
    exported = jax.export.export(policy.act, platforms=PLATFORMS)(observations)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(exported.serialize())
    description = path.with_name(path.name + ".json")
    (action,) = exported.out_avals
    description.write_text(json.dumps({
        "format": "jax.export (serialized; jax.export.deserialize(bytes).call(observations))",
        "observation": {"shape": list(policy.spec.obs_shape), "dtype": policy.obs_dtype.name},
        "call": f"[batch, {', '.join(map(str, policy.spec.obs_shape))}] {policy.obs_dtype.name} -> "
                f"[{', '.join(str(d) for d in action.shape)}] {action.dtype.name}",
        "action_space": action_space(policy.spec, action.dtype.name),
        "platforms": list(PLATFORMS),
        "env": policy.env, "algo": policy.algo, "seed": policy.seed, "step": policy.step,
        "checkpoint": policy.checkpoint.name, "config_sha256": policy.config_sha256,
        "possjax_version": _version("possjax"), "jax_version": jax.__version__,
    }, indent=1) + "\n")
    return path, description


def action_space(spec, dtype: str) -> dict:
    if spec.discrete:
        return {"type": "discrete", "n": spec.num_actions, "dtype": dtype}
    return {"type": "box", "shape": [spec.action_dim], "low": list(spec.action_low), "high": list(spec.action_high),
            "dtype": dtype}


def _version(package: str) -> str | None:
    try:
        return importlib.metadata.version(package)
    except importlib.metadata.PackageNotFoundError:  # a checkout that was never installed
        return None
