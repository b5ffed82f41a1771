"""An env of one's own, outside the package: `possjax.envs.register(name, factory)` in code, and
`env=package.module:function` on the command line, both train."""

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import pytest
from omegaconf import OmegaConf

from possjax import ConfigError, compose_config, envs, train

ROOT = Path(__file__).resolve().parent.parent

# A module a user would write: a corridor of cells 0..length; a step right pays 1, a step left -1, the end ends it.
CORRIDOR = textwrap.dedent('''
    import jax.numpy as jnp

    from possjax.envs import EnvSpec, Environment


    class Corridor(Environment):
        def __init__(self, length):
            self.length = length
            self.spec = EnvSpec(name="corridor", obs_shape=(1,), num_actions=2, max_episode_steps=4 * length)

        def reset_env(self, key, params):
            return jnp.zeros(1, jnp.float32), jnp.int32(0)

        def step_env(self, key, cell, action, params):
            step = 2 * action - 1
            cell = jnp.clip(cell + step, 0, self.length).astype(jnp.int32)
            end = cell == self.length
            return (cell / self.length)[None].astype(jnp.float32), cell, step.astype(jnp.float32), end


    def make_env(length=4):
        return Corridor(length)


    def make_nothing():
        return "not an env"
''')
SMALL = ["algo=dqn", "num_seeds=1", "total_steps=1500", "log_every=500", "eval_every=0", "algo.learning_starts=500",
         "algo.buffer_size=1000", "algo.batch_size=32", "algo.hidden=16"]


@pytest.fixture
def corridor_module(tmp_path, monkeypatch):
    """The module above, importable as `my_corridor` (as a user's module on PYTHONPATH is)."""
    (tmp_path / "my_corridor.py").write_text(CORRIDOR)
    monkeypatch.syspath_prepend(str(tmp_path))
    import my_corridor

    yield my_corridor
    sys.modules.pop("my_corridor", None)


def test_a_registered_env_trains(corridor_module):
    envs.register("corridor", corridor_module.make_env)
    try:
        result = train(jax.random.PRNGKey(0), compose_config(["env=corridor", *SMALL]), progress=False)
        # a new factory under the same name is trained, not the program compiled for the old one
        envs.register("corridor", lambda: corridor_module.make_env(length=1))
        shorter = train(jax.random.PRNGKey(0), compose_config(["env=corridor", *SMALL]), progress=False)
    finally:
        envs._REGISTRY.pop("corridor")
    assert result.summary["env"] == "corridor"
    lengths = result.episodes["episode_length"]
    assert lengths.max() <= 16 and (lengths[-20:] < 16).sum() >= 18, "it learnt to walk to the end (ε-greedy)"
    assert shorter.episodes["episode_length"].max() <= 4 < lengths.max()


def test_module_function_trains_from_the_cli(corridor_module, tmp_path):
    run_dir = tmp_path / "run"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), str(tmp_path)])}
    out = subprocess.run([sys.executable, "-m", "experiments.run", "env=my_corridor:make_env", "+env.length=3", *SMALL,
                          "compile_cache=null", f"hydra.run.dir={run_dir}"], capture_output=True, text=True, cwd=ROOT,
                         env=env)
    assert out.returncode == 0, out.stderr
    saved = OmegaConf.load(run_dir / "config.yaml").env
    assert (saved.name, saved.length) == ("my_corridor:make_env", 3)
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["env"] == "my_corridor:make_env" and summary["env_steps_per_seed"] == 1500
    assert len((run_dir / "metrics.csv").read_text().splitlines()) > 10  # one row per episode


@pytest.mark.parametrize("name, message", [
    ("my_corridor:make_nothing", r"env=my_corridor:make_nothing: its factory returned str, not a possjax.envs.Environment"),
    ("my_corridor:make_more", r"env=my_corridor:make_more: module my_corridor has no function make_more"),
    ("no_such_module:make_env", r"env=no_such_module:make_env: cannot import no_such_module \(No module named"),
])
def test_a_factory_that_makes_no_env_is_refused(corridor_module, name, message):
    with pytest.raises(ValueError, match=message):
        envs.make(name)
    with pytest.raises(ConfigError, match=message):
        train(None, compose_config([f"env={name}", *SMALL]), progress=False)
