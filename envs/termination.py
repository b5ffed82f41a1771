"""Termination predicates on observations, for transitions a model imagines.

The MuJoCo envs terminate in closed form on the physical state (`envs/mujoco.py`,
`is_healthy`). A state model imagines observations, not states, so the predicate
here is the same test written on Gymnasium v5's observation, concat(qpos[1:],
clip(qvel, -10, 10)): obs[0] is the height z = qpos[1], obs[1] the angle qpos[2].

- Hopper: 0.7 < z, -0.2 < angle < 0.2 and |qpos[2:]| = |obs[1:5]| < 100. Hopper
  also ends on |qvel| >= 100, which the clipped observation cannot show (it holds
  ±10 at most), so on such a state this predicate says healthy where the env
  terminates: the one place where they differ.
- Walker2d: 0.8 < z < 2, -1 < angle < 1 (exactly the env's test).

`terminated(name)` returns obs[..., d] -> bool[...] for an env name, or None
for envs without a closed-form predicate here.
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp


def hopper_terminated(obs: jax.Array) -> jax.Array:
    z, angle, joints = obs[..., 0], obs[..., 1], obs[..., 1:5]
    healthy = jnp.all((-100.0 < joints) & (joints < 100.0), axis=-1) & (0.7 < z) & (-0.2 < angle) & (angle < 0.2)
    return ~healthy


def walker2d_terminated(obs: jax.Array) -> jax.Array:
    z, angle = obs[..., 0], obs[..., 1]
    return ~((0.8 < z) & (z < 2.0) & (-1.0 < angle) & (angle < 1.0))


PREDICATES = {
    "hopper": hopper_terminated,
    "sparse_hopper": hopper_terminated,
    "walker2d": walker2d_terminated,
    "sparse_walker2d": walker2d_terminated,
}


def terminated(env_name: str) -> Callable[[jax.Array], jax.Array] | None:
    return PREDICATES.get(env_name)
