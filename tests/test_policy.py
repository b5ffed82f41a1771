"""Trained policies: load_policy is exactly what evaluation measured, its refusals, the exported artefact without
possjax, possjax-eval, and the same policy's return in Gymnasium's CartPole-v1 and in possjax's.

The runs are conftest's `cartpole_dqn_runs` (a small CartPole DQN, checkpoints and evaluations every 5000 of 15000 steps).
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
import sysconfig
import warnings

import gymnasium as gym
import jax
import numpy as np
import pytest
from omegaconf import OmegaConf

import possjax
from possjax import ConfigError, agents, envs
from possjax.checkpoint import CheckpointWarning
from possjax.envs import EnvSpec
from possjax.experiments import evaluate
from possjax.programs import greedy_episode
from possjax.train import load_run


def eval_rows(run_dir):
    with open(run_dir / "eval.csv") as f:
        return {(int(r["step"]), int(r["seed"])): float(r["mean_return"]) for r in csv.DictReader(f)}


def episodes(policy, keys):
    env, params = envs.make("cartpole")
    return evaluate.possjax_episodes(policy, env, params, keys)


def test_loaded_policy_is_what_evaluation_measured(cartpole_dqn_runs):
    run = cartpole_dqn_runs["plain"]
    _, step, state, programs = load_run(run)  # the checkpoint's eval keys
    assert step == 15000
    measured = eval_rows(run)
    for seed in range(3):
        policy = possjax.load_policy(run, seed=seed)
        assert (policy.env, policy.algo, policy.seed, policy.step) == ("cartpole", "dqn", seed, 15000)
        returns, lengths = episodes(policy, programs.loop.eval_keys(state.eval_key[seed], step))
        assert returns.mean() == measured[step, seed]  # the same episodes, bit for bit
        observations = np.random.default_rng(seed).normal(0, 0.5, (64, 4)).astype(np.float32)
        batch = np.asarray(policy(observations))
        assert batch.shape == (64,) and batch.dtype == np.int32 and len(set(batch)) == 2
        assert batch[:8].tolist() == [int(policy(obs)) for obs in observations[:8]]  # one at a time: the same
    with pytest.raises(ValueError, match=r"one observation of shape \(4,\) or a batch of shape \[B, 4\]; got \(3,\)"):
        policy(np.zeros(3, np.float32))


SPECS = {"discrete": EnvSpec("discrete", (4,), 500, num_actions=3),
         "continuous": EnvSpec("continuous", (5,), 1000, action_low=(-1.0,) * 2, action_high=(1.0,) * 2)}


@pytest.mark.parametrize("algo", agents.names())
def test_no_greedy_action_draws_on_its_key(algo):
    """load_policy passes one fixed key: the greedy action must not depend on it (evaluation's differs per step)."""
    cfg = agents.complete({"name": algo})
    spec = (envs.make("two_state")[0].spec if algo == "atomic" else
            SPECS["continuous" if algo in ("ddpg", "zerostep", "onestep") else "discrete"])
    agent = agents.get(algo).make(spec, cfg)
    state = agent.init(jax.random.PRNGKey(0))
    act = jax.jit(jax.vmap(lambda obs, key: agent.act(state, obs, key, False)))
    obs = np.abs(np.random.default_rng(1).normal(size=(32, *spec.obs_shape))).astype(np.float32)
    if algo == "atomic":
        obs = np.eye(spec.obs_shape[0], dtype=np.float32)[np.arange(32) % spec.obs_shape[0]]
    first, second = (act(obs, jax.random.split(jax.random.PRNGKey(k), 32)) for k in (1, 2))
    np.testing.assert_array_equal(first, second)


def test_refusals_name_what_is_wrong(cartpole_dqn_runs, tmp_path):
    run = cartpole_dqn_runs["plain"]
    with pytest.raises(ConfigError, match=r"no such directory"):
        possjax.load_policy(tmp_path / "nowhere")
    with pytest.raises(ConfigError, match=r"not a possjax run directory: it has no config.yaml"):
        possjax.load_policy(tmp_path)
    with pytest.raises(ConfigError, match=r"seed=3 is not a seed of .*: the run has 3 seeds \(0 to 2\)"):
        possjax.load_policy(run, seed=3)
    bare = tmp_path / "bare"
    bare.mkdir()
    shutil.copy(run / "config.yaml", bare)
    with pytest.raises(ConfigError, match=r"run directory .*bare: the run has no completed checkpoint"):
        possjax.load_policy(bare)
    sweep = tmp_path / "sweep"
    (sweep / "0-lr=0.001").mkdir(parents=True)
    shutil.copy(run / "config.yaml", sweep / "sweep.yaml")
    shutil.copy(run / "config.yaml", sweep / "0-lr=0.001")
    with pytest.raises(ConfigError, match=r"is a sweep's folder; .* load one of its variants, 0-lr=0.001\."):
        possjax.load_policy(sweep)

    damaged = tmp_path / "damaged"
    shutil.copytree(run, damaged)
    newest = damaged / "checkpoints" / "step_0000015000"
    leaf = next(p for p in sorted((newest / "state").rglob("*")) if p.is_file() and p.stat().st_size > 64)
    leaf.write_bytes(b"\0" * leaf.stat().st_size)
    with pytest.warns(CheckpointWarning, match=r"step_0000015000 is damaged .* using the older intact checkpoint "
                                               r".*step_0000010000"):
        policy = possjax.load_policy(damaged)
    assert policy.step == 10000  # as resume falls back
    older = damaged / "checkpoints" / "step_0000010000" / "state"
    leaf = next(p for p in sorted(older.rglob("*")) if p.is_file() and p.stat().st_size > 64)
    leaf.write_bytes(b"\0" * leaf.stat().st_size)
    with pytest.raises(ConfigError, match=r"every checkpoint of the run is damaged"), warnings.catch_warnings():
        warnings.simplefilter("ignore", CheckpointWarning)
        possjax.load_policy(damaged)

    edited = tmp_path / "edited"
    shutil.copytree(run, edited)
    cfg = OmegaConf.load(edited / "config.yaml")
    cfg.algo.gamma = 0.5
    OmegaConf.save(cfg, edited / "config.yaml")
    with pytest.raises(ConfigError, match=r"another config than its run's config.yaml says \(algo.gamma"):
        possjax.load_policy(edited)


# Run in a process that has jax but cannot import possjax: isolated (-I: no PYTHONPATH, no user site, not the
# working directory) and without `site` (-S), so no .pth file runs (pip install -e's finder is one); the site
# directories are put on sys.path by hand.
STANDALONE = """
import sys
sys.path += sys.argv[1].split(":")
try:
    import possjax
except ModuleNotFoundError:
    pass
else:
    raise SystemExit("possjax is importable here: " + possjax.__file__)
import jax, numpy as np
policy = jax.export.deserialize(open(sys.argv[2], "rb").read())
np.save(sys.argv[4], np.asarray(policy.call(np.load(sys.argv[3]))))
"""


def run_without_possjax(code: str, *args, cwd):
    site_dirs = sorted({sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]})
    environment = {"PATH": os.environ.get("PATH", "/usr/bin:/bin"), "HOME": str(cwd), "JAX_PLATFORMS": "cpu"}
    out = subprocess.run([sys.executable, "-I", "-S", "-c", code, ":".join(site_dirs), *map(str, args)], cwd=cwd,
                         env=environment, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-3000:]
    return out.stdout


def test_a_checkpoint_rotated_away_while_it_is_read_is_not_called_corrupt(cartpole_dqn_runs, tmp_path, monkeypatch):
    """A run that trains on removes its older checkpoints (keep_checkpoints). One removed after load_policy chose
    it was reported "corrupt or unreadable: FileNotFoundError" (while it was read) or "damaged" (while it was
    hashed); now the newest one that is there is read, without a word."""
    import orbax.checkpoint as ocp

    from possjax import checkpoint

    run = tmp_path / "live"
    shutil.copytree(cartpole_dqn_runs["plain"], run)
    newest, older = run / "checkpoints" / "step_0000015000", run / "checkpoints" / "step_0000010000"
    restore, digests = ocp.PyTreeCheckpointer.restore, checkpoint._digests

    def rotated_while_read(self, directory, *args, **kwargs):
        if directory.parent == newest.resolve():  # chosen, and then removed by the run, mid-read
            shutil.rmtree(newest)
        return restore(self, directory, *args, **kwargs)

    def rotated_while_hashed(state_dir):
        if state_dir.parent == newest:
            shutil.rmtree(newest)
        return digests(state_dir)

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no warning of a damaged checkpoint
        monkeypatch.setattr(ocp.PyTreeCheckpointer, "restore", rotated_while_read)
        assert possjax.load_policy(run).step == 10000
        monkeypatch.setattr(ocp.PyTreeCheckpointer, "restore", restore)
        shutil.copytree(cartpole_dqn_runs["plain"] / "checkpoints" / newest.name, newest)
        monkeypatch.setattr(checkpoint, "_digests", rotated_while_hashed)
        assert possjax.load_policy(run).step == 10000
    assert older.is_dir() and not newest.exists()


def test_exported_policy_runs_with_jax_alone(cartpole_dqn_runs, tmp_path):
    run = cartpole_dqn_runs["plain"]
    artefact, description = possjax.export_policy(run, tmp_path / "cartpole.policy", seed=1)
    meta = json.loads(description.read_text())
    saved = json.loads((run / "checkpoints" / "step_0000015000" / "meta.json").read_text())
    assert meta["observation"] == {"shape": [4], "dtype": "float32"}
    assert meta["action_space"] == {"type": "discrete", "n": 2, "dtype": "int32"}
    assert meta["call"] == "[batch, 4] float32 -> [batch] int32"
    assert (meta["env"], meta["algo"], meta["seed"], meta["step"]) == ("cartpole", "dqn", 1, 15000)
    assert meta["config_sha256"] == saved["config_sha256"] and meta["jax_version"] == jax.__version__

    observations = np.random.default_rng(0).normal(0, 0.5, (256, 4)).astype(np.float32)
    np.save(tmp_path / "obs.npy", observations)
    run_without_possjax(STANDALONE, artefact, tmp_path / "obs.npy", tmp_path / "actions.npy", cwd=tmp_path)
    actions = np.load(tmp_path / "actions.npy")
    expected = np.asarray(possjax.load_policy(run, seed=1)(observations))
    assert actions.dtype == np.int32 and len(set(actions)) == 2
    np.testing.assert_array_equal(actions, expected)


def test_policy_scores_in_gymnasium_what_it_scores_in_possjax(cartpole_dqn_runs):
    """The same policy from the same initial states in Gymnasium's CartPole-v1 and in possjax's.

    The dynamics are the same and deterministic, but possjax steps them in float32 and Gymnasium in float64: the
    episodes agree step for step until the rounding flips an action where the policy's two Q-values nearly tie,
    after which both go on balancing. So: the first 50 steps of every episode the same, the returns of a
    third of them or more identical, and each seed's mean return within 3 %.
    """
    env, params = envs.make("cartpole")
    reference = gym.make("CartPole-v1")
    identical = 0
    for seed in range(3):
        policy = possjax.load_policy(cartpole_dqn_runs["plain"], seed=seed)
        keys = jax.random.split(jax.random.PRNGKey(100 + seed), 10)
        record = jax.jit(jax.vmap(lambda key: greedy_episode(env, params, lambda obs, _: policy.act(obs), key,
                                                             record=True)))
        ours, lengths, states, _ = jax.device_get(record(keys))
        assert np.all(ours == lengths) and lengths.max() > 100  # policies that balance a while
        s = states.env_state
        trajectories = np.stack([s.x, s.x_dot, s.theta, s.theta_dot], -1)  # [episode, step, 4]: each step's obs
        theirs = []
        for trajectory, length in zip(trajectories, lengths):
            reference.reset(seed=0)
            reference.unwrapped.state = trajectory[0].astype(np.float64)
            seen, total, done = [trajectory[0]], 0.0, False
            while not done:
                obs, reward, terminated, truncated, _ = reference.step(int(policy(seen[-1])))
                seen.append(obs)
                total, done = total + reward, terminated or truncated
            theirs.append(total)
            steps = min(50, len(seen) - 1, int(length))  # the observations each step acted on
            np.testing.assert_allclose(np.array(seen[:steps]), trajectory[:steps], rtol=1e-4, atol=1e-5)
        theirs = np.array(theirs)
        identical += int(np.sum(theirs == ours))
        assert abs(theirs.mean() - ours.mean()) <= 0.03 * ours.mean(), (seed, ours, theirs)
    assert identical >= 10, identical


def test_possjax_eval_prints_both_envs(cartpole_dqn_runs, capsys):
    evaluate.main([str(cartpole_dqn_runs["plain"]), "--seed", "2", "--episodes", "20", "--gymnasium"])
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("cartpole/dqn, seed 2 at env step 15000 (")
    assert out[1].startswith("possjax cartpole: return ") and out[1].endswith("over 20 episodes")
    assert out[2].startswith("Gymnasium CartPole-v1: return ") and out[2].endswith("over 20 episodes")


def test_possjax_eval_refuses_an_env_without_a_twin(cartpole_dqn_runs, tmp_path, capsys):
    cfg = OmegaConf.load(cartpole_dqn_runs["plain"] / "config.yaml")
    cfg.env.name = "stochastic_cartpole"
    OmegaConf.save(cfg, tmp_path / "config.yaml")
    with pytest.raises(SystemExit) as stop:
        evaluate.main([str(tmp_path), "--gymnasium"])
    assert stop.value.code == 2
    assert capsys.readouterr().err.strip() == (
        "error: env=stochastic_cartpole has no exact Gymnasium twin; the envs that have one: cartpole (CartPole-v1), "
        "lunar_lander (LunarLander-v3), hopper (Hopper-v5), walker2d (Walker2d-v5), half_cheetah (HalfCheetah-v5).")
