"""Hydra launchers: a --multirun through submitit_local runs each job as an ordinary run, and possjax's launcher
defaults (one job = one run with all its seeds, a CPU core per seed) reach Hydra.

The multirun uses tests/test_train.py's CLI config (SMALL, 2000 steps, the default compile cache), so its jobs load
the programs test_train.py's CLI test compiled into the cache; this file runs right after it (test_train_*), and
its in-process reference run reuses that file's compiled programs too.
"""

import csv
import os
import subprocess
import sys
from pathlib import Path

import jax
import pytest
from omegaconf import OmegaConf

from possjax import compose_config, train

ROOT = Path(__file__).resolve().parent.parent
SMALL = ["env=cartpole", "algo=dqn", "log_every=1000", "eval_every=2000", "eval_episodes=2",
         "algo.learning_starts=1000", "algo.buffer_size=5000", "algo.batch_size=64"]


def read(path):
    with open(path) as f:
        return list(csv.reader(f))


def test_submitit_local_multirun_runs_each_job_as_an_ordinary_run(tmp_path):
    pytest.importorskip("hydra_plugins.hydra_submitit_launcher", reason="pip install 'possjax[launchers]'")
    sweep = tmp_path / "sweep"
    out = subprocess.run([sys.executable, "-m", "experiments.run", "--multirun", "hydra/launcher=submitit_local",
                          *SMALL, "total_steps=2000", "seed=0,1", f"hydra.sweep.dir={sweep}"],
                         capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]

    jobs = sorted(p.name for p in sweep.iterdir() if not p.name.startswith("."))
    assert jobs == ["0-cartpole-dqn", "1-cartpole-dqn", "multirun.yaml"]  # where the basic launcher puts them
    logs = sorted((sweep / ".submitit").glob("*/*_0_log.out"))
    assert len(logs) == 2 and any("cartpole/dqn: mean return" in p.read_text() for p in logs)  # the jobs' output
    for n in (0, 1):
        run = sweep / f"{n}-cartpole-dqn"
        assert OmegaConf.load(run / "config.yaml").seed == n
        assert {r[1] for r in read(run / "metrics.csv")[1:]} == {"0", "1", "2"}  # one job: the run with all its seeds
        assert (run / "summary.json").is_file() and (run / "checkpoints").is_dir()

    alone = train(jax.random.PRNGKey(0), compose_config(SMALL + ["total_steps=2000"]), tmp_path / "alone",
                  progress=False)  # what `python -m experiments.run ... seed=0` computes, bit for bit
    for name in ("metrics.csv", "eval.csv", "updates.csv"):
        assert read(sweep / "0-cartpole-dqn" / name) == read(tmp_path / "alone" / name), name
    assert read(sweep / "1-cartpole-dqn" / "metrics.csv") != read(sweep / "0-cartpole-dqn" / "metrics.csv")
    assert alone.summary["env_steps_per_seed"] == 2000


def hydra_launcher(name, *overrides):
    """The launcher config `python -m experiments.run --multirun hydra/launcher=NAME ...` would use."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from possjax.experiments import conf, launchers

    launchers.register()
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(conf.DIR), version_base=None):
        cfg = compose(config_name="config", overrides=[f"hydra/launcher={name}", *overrides], return_hydra_config=True)
    return cfg.hydra.launcher


def test_launcher_defaults_make_one_job_one_run_with_a_core_per_seed():
    pytest.importorskip("hydra_plugins.hydra_joblib_launcher", reason="pip install 'possjax[launchers]'")
    pytest.importorskip("hydra_plugins.hydra_submitit_launcher", reason="pip install 'possjax[launchers]'")
    cores = len(os.sched_getaffinity(0))
    assert hydra_launcher("joblib", "num_seeds=2").n_jobs == max(1, cores // 2)
    assert hydra_launcher("joblib").prefer == "processes"
    slurm = hydra_launcher("submitit_slurm", "num_seeds=5", "hydra.launcher.partition=gpu")
    assert (slurm.nodes, slurm.tasks_per_node, slurm.cpus_per_task) == (1, 1, 5)
    assert slurm.partition == "gpu" and slurm.timeout_min == 1440
    # SIGUSR2 two minutes before the time limit, then a checkpoint and a requeue (tests/test_preemption.py)
    assert slurm.signal_delay_s == 120 and slurm.max_num_timeout == 20
    assert slurm.submitit_folder.endswith("/.submitit/%j")  # the jobs' logs beside the runs, not in them
    local = hydra_launcher("submitit_local")
    assert (local.tasks_per_node, local.cpus_per_task, local._target_.rsplit(".", 1)[-1]) == (1, 3, "LocalLauncher")


def test_a_launcher_whose_plugin_is_missing_is_refused_in_one_line(monkeypatch):
    from possjax.experiments import launchers

    def no_plugins(name):
        raise ImportError(name)

    monkeypatch.setattr(launchers.importlib, "import_module", no_plugins)
    assert launchers.missing_plugin(["--multirun", "hydra/launcher=submitit_slurm", "seed=0,1"]) == (
        'hydra/launcher=submitit_slurm needs the hydra-submitit-launcher package: pip install "possjax[launchers]"')
    assert launchers.missing_plugin(["--multirun", "seed=0,1"]) is None  # the basic launcher needs nothing
