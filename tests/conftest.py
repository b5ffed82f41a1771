"""Shared test set-up: one XLA CPU device per seed, as the CLI does (before any JAX work)."""

import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("MUJOCO_GL", "egl")


import jax  # noqa: E402

from possjax.devices import prepare_cpu  # noqa: E402

prepare_cpu(4)  # the tests run up to 4 seeds in this process (so 3-seed runs here have an idle device)
jax.devices()  # start JAX now: a test's own prepare_cpu must not shrink the device count for later tests
