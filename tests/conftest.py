"""Shared test set-up: one XLA CPU device per seed, as the CLI does (before any JAX work)."""

import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("MUJOCO_GL", "egl")


from possjax.devices import prepare_cpu  # noqa: E402

prepare_cpu(3)
