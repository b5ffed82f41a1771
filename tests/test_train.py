"""The training loop: reproducibility, resume, bad input, divergence, the CLI.

All runs here share one small DQN config so its programs compile once.
"""

import csv
import subprocess
import sys
from pathlib import Path

import chex
import jax
import numpy as np
import pytest

import possjax
from possjax import ConfigError, TrainingDiverged, checkpoint, compose_config, train
from possjax.programs import ProgramCache
import importlib

train_module = importlib.import_module("possjax.train")  # the module (possjax.train is also the function)

SMALL = ["env=cartpole", "algo=dqn", "log_every=1000", "eval_every=2000", "eval_episodes=2",
         "algo.learning_starts=1000", "algo.buffer_size=5000", "algo.batch_size=64"]


def small(*overrides):
    return compose_config(SMALL + list(overrides))


def read(path):
    with open(path) as f:
        return list(csv.reader(f))


@pytest.fixture(scope="module")
def full_run(tmp_path_factory):
    """6000 steps in one go, checkpointing every 2000."""
    run_dir = tmp_path_factory.mktemp("full")
    result = train(jax.random.PRNGKey(7), small("total_steps=6000", "checkpoint_every=2000"), run_dir, progress=False)
    return run_dir, result


def test_same_key_same_numbers_and_seeds_differ(full_run):
    _, result = full_run
    again = train(jax.random.PRNGKey(7), small("total_steps=6000"), progress=False)
    chex.assert_trees_all_equal(result.state.agent, again.state.agent, strict=True)
    np.testing.assert_array_equal(result.episodes["episode_return"], again.episodes["episode_return"])

    per_seed = [result.returns(s) for s in range(3)]
    assert len({tuple(r[:20]) for r in per_seed}) == 3, "the three seeds must not share episodes"
    params = result.state.agent.params["params"]["Dense_0"]["kernel"]
    assert not np.allclose(params[0], params[1]) and not np.allclose(params[1], params[2])

    other = train(jax.random.PRNGKey(8), small("total_steps=2000"), progress=False)
    assert not np.array_equal(other.returns(0)[:10], result.returns(0)[:10])


def test_outputs_of_a_run(full_run):
    run_dir, result = full_run
    for name in ("config.yaml", "metrics.csv", "eval.csv", "updates.csv", "summary.json"):
        assert (run_dir / name).is_file(), name
    assert read(run_dir / "metrics.csv")[0] == ["step", "seed", "episode_return", "episode_length"]
    assert [s for s, _ in checkpoint.completed(run_dir)] == [4000, 6000]  # keep_checkpoints=2
    assert result.summary["env_steps_per_seed"] == 6000 and result.summary["compile_seconds"] >= 0  # 0: compiled earlier
    assert sorted(set(result.evals["step"].tolist())) == [2000, 4000, 6000]
    ep = result.episodes
    assert np.all(ep["episode_return"] == ep["episode_length"])  # CartPole pays 1 per step
    assert ep["step"].max() <= 6000 and np.all(np.diff(ep["step"]) >= 0)


def test_evaluations_and_checkpoints_at_their_multiples_and_a_last_evaluation(tmp_path):
    """Chunks of 1000 steps; an evaluation every 2500 and a checkpoint every 3500 env steps happen at those
    multiples (the chunk is cut there, not at the first chunk end past them), the end is evaluated, and the cuts
    change no step of training: the same episodes as a run that never evaluates or checkpoints."""
    aligned = train(jax.random.PRNGKey(5), small("total_steps=11000", "eval_every=2500", "checkpoint_every=3500",
                                                  "keep_checkpoints=5"), tmp_path / "aligned", progress=False)
    assert sorted(set(aligned.evals["step"].tolist())) == [2500, 5000, 7500, 10000, 11000]
    assert [s for s, _ in checkpoint.completed(tmp_path / "aligned")] == [3500, 7000, 10500, 11000]
    plain = train(jax.random.PRNGKey(5), small("total_steps=11000", "eval_every=0",
                                                "checkpoint_every=0"), progress=False)
    for s in range(3):
        np.testing.assert_array_equal(aligned.returns(s), plain.returns(s))
    short = train(jax.random.PRNGKey(5), small("total_steps=1500", "eval_every=25000", "checkpoint_every=0"),
                  tmp_path / "short", progress=False)
    assert (tmp_path / "short" / "eval.csv").is_file() and len(short.summary["final_eval_return"]) == 3
    assert sorted(set(short.evals["step"].tolist())) == [1500]


def test_warm_up_learning_and_a_short_last_chunk_run_one_compiled_program():
    """Warm-up (no updates), full chunks and the shorter last chunk are one program: learning and the block
    count are its inputs (each MJX compile takes tens of seconds)."""
    cfg = small("total_steps=2500", "eval_every=0")
    programs = train_module.PROGRAMS.get(cfg, 3)  # shared with other tests' runs of this config (other log_every)
    before = set(programs.compiled_names())
    result = train(jax.random.PRNGKey(3), cfg, progress=False)
    blocks = train_module.Schedule.of(cfg)
    assert ("chunk", blocks.chunk_blocks) in programs.compiled_names()
    assert {k for k in programs.compiled_names() if k[0] == "chunk"} - before <= {("chunk", blocks.chunk_blocks)}
    assert result.summary["env_steps_per_seed"] == 2500
    assert sorted(set(result.updates["step"].tolist())) == [2000, 2500]  # no update metrics for the warm-up chunk
    assert result.episodes["step"].max() <= 2500 and len(result.returns(0)) > 0


def test_resume_is_bit_identical(full_run, tmp_path):
    run_dir, result = full_run
    half = tmp_path / "half"
    train(jax.random.PRNGKey(7), small("total_steps=3000", "checkpoint_every=2000"), half, progress=False)
    resumed_cfg = compose_config(SMALL + [f"resume={half}", "total_steps=6000", "checkpoint_every=2000"])
    resumed = train(jax.random.PRNGKey(123), resumed_cfg, tmp_path / "resumed", progress=False)  # key unused
    chex.assert_trees_all_equal(result.state, resumed.state, strict=True)
    for name in ("metrics.csv", "eval.csv", "updates.csv"):
        assert read(run_dir / name) == read(tmp_path / "resumed" / name), name
    assert (half / "metrics.csv").is_file()  # the earlier run is left as it was


def test_killed_run_loses_only_steps_since_last_checkpoint(full_run, tmp_path, monkeypatch):
    run_dir, result = full_run
    original = possjax.logs.RunLog.progress

    def killed_at_5000(self, step, timing):
        original(self, step, timing)
        if step == 5000:
            raise KeyboardInterrupt

    monkeypatch.setattr(possjax.logs.RunLog, "progress", killed_at_5000)
    with pytest.raises(KeyboardInterrupt):
        train(jax.random.PRNGKey(7), small("total_steps=6000", "checkpoint_every=2000"), tmp_path / "killed",
              progress=False)
    monkeypatch.setattr(possjax.logs.RunLog, "progress", original)
    assert checkpoint.latest(tmp_path / "killed")[0] == 4000
    resumed = train(None, compose_config([f"resume={tmp_path / 'killed'}"]), tmp_path / "again", progress=False)
    chex.assert_trees_all_equal(result.state, resumed.state, strict=True)
    assert read(run_dir / "metrics.csv") == read(tmp_path / "again" / "metrics.csv")


def test_nan_stops_the_run_naming_step_and_seed_and_keeps_last_checkpoint(tmp_path):
    cfg = small("total_steps=20000", "checkpoint_every=1000", "algo.lr=1e8", "eval_every=0")
    with pytest.raises(TrainingDiverged, match=r"NaN/inf in the loss or parameters at env step \d+ of seed \d.*last good checkpoint is"):
        train(jax.random.PRNGKey(0), cfg, tmp_path, progress=False)
    _, step, restored, _ = train_module.load_run(tmp_path)
    chex.assert_tree_all_finite(restored.agent)
    assert step < 20000


@pytest.fixture
def no_compile(monkeypatch):
    """Bad configs must be refused before any program is built."""
    def refuse(*_):
        raise AssertionError("a program was built for a bad config")

    monkeypatch.setattr(ProgramCache, "get", refuse)


@pytest.mark.parametrize("overrides, message", [
    (["env.name=cartpol"], r"Unknown env 'cartpol'. Registered envs: .*cartpole.*stochastic_cartpole"),
    (["algo.name=dqm"], r"Unknown algo 'dqm'. Registered algos: .*dqn"),
    (["algo.batch_size=6000"], r"batch_size \(6000\) is larger than algo.buffer_size \(5000\)"),
    (["total_steps=0"], r"total_steps must be a positive integer, got 0"),
    (["num_seeds=-1"], r"num_seeds must be a positive integer"),
    (["algo.buffer_size=0"], r"algo.buffer_size must be a positive integer"),
    (["total_steps=500"], r"algo.learning_starts \(1000\) must be below total_steps \(500\)"),
    (["algo.epsilon=2"], r"algo.epsilon must be a number in \[0, 1\], got 2"),
])
def test_bad_config_is_refused_before_compile(no_compile, overrides, message):
    with pytest.raises(ConfigError, match=message):
        train(jax.random.PRNGKey(0), small(*overrides), progress=False)


@pytest.mark.parametrize("env, algo, message", [
    ("hopper", "dqn", r"algo=dqn needs a discrete action space, but env=hopper has a continuous"),
    ("cartpole", "ddpg", r"env=cartpole has a discrete \(2 actions\) action space"),
    ("cartpole", "atomic", r"one-hot"),
])
def test_algo_that_cannot_act_in_the_env_is_refused(no_compile, env, algo, message):
    with pytest.raises(ConfigError, match=message):
        train(jax.random.PRNGKey(0), compose_config([f"env={env}", f"algo={algo}"]), progress=False)


def test_bad_resume_targets(full_run, tmp_path, no_compile):
    run_dir, _ = full_run
    with pytest.raises(ConfigError, match="no such directory"):
        compose_config([f"resume={tmp_path / 'nowhere'}"])
    with pytest.raises(ConfigError, match="not a possjax run directory"):
        compose_config([f"resume={tmp_path}"])
    with pytest.raises(ConfigError, match="dqn run; it cannot continue as algo=pdqn"):
        compose_config([f"resume={run_dir}", "algo=pdqn"])
    with pytest.raises(ConfigError, match="algo.lr was 0.001 in that run"):
        compose_config([f"resume={run_dir}", "algo.lr=0.1"])
    foreign = small("total_steps=9000", "algo.gamma=0.5")  # a Python user pointing resume at another experiment
    foreign.resume = str(run_dir)
    with pytest.raises(ConfigError, match="different experiment: algo"):
        train(None, foreign, progress=False)
    done = compose_config([f"resume={run_dir}"])
    with pytest.raises(ConfigError, match="already reached step 6000"):
        train(None, done, progress=False)
    with pytest.raises(ConfigError, match="already holds a run of another config"):
        train(None, small("total_steps=2000", "algo.lr=0.01"), run_dir, progress=False)
    with pytest.raises(ConfigError, match="already holds this run, finished"):
        train(None, small("total_steps=2000"), run_dir, progress=False)


def test_missing_checkpoint(full_run, tmp_path):
    """(Damaged checkpoints: tests/test_faults.py.)"""
    import shutil

    run_dir, _ = full_run
    broken = tmp_path / "broken"
    shutil.copytree(run_dir, broken)
    shutil.rmtree(broken / "checkpoints")
    with pytest.raises(ConfigError, match="no completed checkpoint"):
        train(None, compose_config([f"resume={broken}", "total_steps=8000"]), progress=False)


def test_dqn_learns_cartpole():
    result = train(jax.random.PRNGKey(0), compose_config(["total_steps=40000", "eval_every=40000"]), progress=False)
    first = np.mean([result.returns(s)[:20].mean() for s in range(3)])
    final_eval = np.mean(result.summary["final_eval_return"])
    print(f"first 20 episodes: {first:.1f}, greedy evaluation at 40k steps: {final_eval:.1f}")
    assert first < 40 and final_eval > 150


def test_cli_run_and_plot(tmp_path):
    run_dir = tmp_path / "cli"
    cmd = [sys.executable, "-m", "experiments.run", *SMALL, "total_steps=2000", f"hydra.run.dir={run_dir}"]
    out = subprocess.run(cmd, capture_output=True, text=True, cwd=Path(__file__).parent.parent)
    assert out.returncode == 0, out.stderr
    assert "env-steps/s" in out.stdout and "cartpole/dqn" in out.stderr  # summary line and progress bar
    assert (run_dir / "summary.json").is_file()
    plot = subprocess.run([sys.executable, "-m", "experiments.plot", str(run_dir)], capture_output=True, text=True,
                          cwd=Path(__file__).parent.parent)
    assert plot.returncode == 0, plot.stderr
    assert (run_dir / "returns.png").stat().st_size > 10_000

    bad = subprocess.run([sys.executable, "-m", "experiments.run", "algo.batch_size=10", "algo.buffer_size=5",
                          f"hydra.run.dir={tmp_path / 'bad'}"], capture_output=True, text=True,
                         cwd=Path(__file__).parent.parent)
    assert bad.returncode == 2 and "error: algo.batch_size (10) is larger than algo.buffer_size (5)" in bad.stderr


def test_plot_labels_name_what_differs(tmp_path):
    from omegaconf import OmegaConf

    from possjax.experiments.plot import labels

    def run(name, *overrides):
        (tmp_path / name).mkdir()
        OmegaConf.save(compose_config(list(overrides)), tmp_path / name / "config.yaml")
        return tmp_path / name

    ddpg, onestep = run("a", "env=hopper", "algo=ddpg"), run("b", "env=hopper", "algo=onestep")
    # onestep's own keys (samples, state_model, ...) are not differences from ddpg: the name says it.
    assert labels([ddpg, onestep]) == ["hopper/ddpg", "hopper/onestep"]
    quantile = run("c", "env=hopper", "algo=onestep", "algo.state_model=quantile")
    assert labels([onestep, quantile]) == ["hopper/onestep state_model=gaussian", "hopper/onestep state_model=quantile"]
    # A sweep's options still name its variants beside a baseline that lacks them.
    assert labels([ddpg, onestep, quantile]) == [
        "hopper/ddpg", "hopper/onestep state_model=gaussian", "hopper/onestep state_model=quantile"]


def test_cli_help_lists_the_choices_a_user_picks():
    """--help names every algo and env file of experiments/conf and the env forms that have no file, and none of
    the internal groups (the env group's factory/gymnax/brax files, protocol_algo, protocol_env)."""
    root = Path(__file__).parent.parent
    out = subprocess.run([sys.executable, "-m", "experiments.run", "--help"], capture_output=True, text=True, cwd=root)
    assert out.returncode == 0, out.stderr
    words = set(out.stdout.replace(",", " ").split())
    named = set(out.stdout.split("== Choices ==")[1].split("env=gymnax/<id>")[0].replace(",", " ").split())
    internal = {"factory", "gymnax", "brax"}
    for group in ("algo", "env"):
        for path in (root / "experiments" / "conf" / group).glob("*.yaml"):
            assert (path.stem in named) != (path.stem in internal), (group, path.stem)
    for form in ("env=gymnax/<id>", "env=brax/<name>", "env=package.module:function", "resume=RUN_DIR"):
        assert form in words, form
    assert "protocol_algo" not in out.stdout and "protocol_env" not in out.stdout and "factory" not in words
