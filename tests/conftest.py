"""Shared test set-up: one XLA CPU device per seed, as the CLI does (before any JAX work)."""

import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("MUJOCO_GL", "egl")


import jax  # noqa: E402

from possjax.devices import prepare_cpu  # noqa: E402

prepare_cpu(4)  # the tests run up to 4 seeds in this process (so 3-seed runs here have an idle device)
jax.devices()  # start JAX now: a test's own prepare_cpu must not shrink the device count for later tests


import pytest  # noqa: E402

# tests/test_train.py's small CartPole DQN (the same compiled programs when the suite runs in one process).
SMALL_CARTPOLE_DQN = ["env=cartpole", "algo=dqn", "log_every=1000", "eval_every=5000", "eval_episodes=2",
                      "algo.learning_starts=1000", "algo.buffer_size=5000", "algo.batch_size=64",
                      "total_steps=15000", "checkpoint_every=5000"]


@pytest.fixture(scope="session")
def cartpole_dqn_runs(tmp_path_factory):
    """Two runs of one small CartPole DQN (3 seeds, 15000 steps, evaluated and checkpointed every 5000; the last
    two checkpoints kept), the second with eval_video=true and logger=tensorboard: {"plain": dir, "video": dir}.
    Its greedy seeds balance 500, 132 and 342 steps at the end."""
    from possjax import compose_config, train

    root = tmp_path_factory.mktemp("cartpole_dqn")
    runs = {"plain": [], "video": ["eval_video=true", "logger=tensorboard"]}
    for name, extra in runs.items():
        train(jax.random.PRNGKey(7), compose_config(SMALL_CARTPOLE_DQN + extra), root / name, progress=False)
    return {name: root / name for name in runs}
