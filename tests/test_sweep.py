"""Sweeps: numeric hyperparameters vmapped in one compiled program, each variant an ordinary run directory.

One tiny CartPole DQN config, 2 learning rates × 2 seeds: 4 lanes, the 4 CPU devices conftest.py gives.
Two programs are compiled, the sweep's (4 lanes) and the runs' alone (2 lanes, once for both rates: the
rate is an input of the program); resuming reuses them.
"""

import csv
import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import orbax.checkpoint as ocp
import pytest
from omegaconf import OmegaConf

from possjax import ConfigError, checkpoint, compose_config, train, train_sweep
from possjax.experiments import reproduce
from possjax.experiments.plot import find_runs, labels
from possjax.sweep import variants
from test_train_loggers import as_float32, csv_series, tensorboard_series

ROOT = Path(__file__).resolve().parent.parent
TINY = ["env=cartpole", "algo=dqn", "num_seeds=2", "log_every=1000", "eval_every=0", "checkpoint_every=1000",
        "keep_checkpoints=3", "algo.learning_starts=0", "algo.buffer_size=2000", "algo.batch_size=32",
        "algo.hidden=32"]
RATES = (0.001, 0.003)
HAVE_TENSORBOARD = all(importlib.util.find_spec(p) for p in ("tensorboardX", "tensorboard"))  # possjax[tensorboard]
NAMES = ("0-lr=0.001", "1-lr=0.003")


def read(path):
    with open(path) as f:
        return list(csv.reader(f))


def rows_upto(path, step):
    header, *rows = read(path)
    return [header] + [r for r in rows if int(r[0]) <= step]


def state_at(run_dir, step):
    """The leaves of a run's checkpoint at `step`, as saved."""
    saved = ocp.PyTreeCheckpointer().restore(dict(checkpoint.completed(run_dir))[step].resolve() / "state")
    return [np.asarray(saved[k]) for k in sorted(saved)]


def leaves(tree):
    return [np.asarray(x) for x in jax.tree.leaves(jax.device_get(tree))]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The sweep (stopped at 2000 steps) and each learning rate run alone (3000 steps)."""
    base = tmp_path_factory.mktemp("sweep")
    swept = train_sweep(jax.random.PRNGKey(0), compose_config(TINY + ["total_steps=2000", "sweep.algo.lr=[0.001,0.003]"]),
                        base / "sweep", progress=False)
    alone = [train(jax.random.PRNGKey(0), compose_config(TINY + [f"algo.lr={lr}", "total_steps=3000"]),
                   base / f"alone_{lr}", progress=False) for lr in RATES]
    return base, swept, alone


def test_each_variant_is_its_run_alone(runs):
    base, swept, _ = runs
    for name, lr, result in zip(NAMES, RATES, swept):
        variant, alone = base / "sweep" / name, base / f"alone_{lr}"
        assert result.variant == {"algo.lr": lr}
        for file in ("metrics.csv", "updates.csv"):
            assert read(variant / file) == rows_upto(alone / file, 2000), (name, file)
        for a, b in zip(state_at(variant, 2000), state_at(alone, 2000), strict=True):
            np.testing.assert_array_equal(a, b)
    # the lanes really trained with different rates
    assert read(base / "sweep" / NAMES[0] / "updates.csv") != read(base / "sweep" / NAMES[1] / "updates.csv")


def test_a_sweep_is_a_folder_of_ordinary_runs(runs):
    base, _, _ = runs
    sweep_dir = base / "sweep"
    assert sorted(p.name for p in sweep_dir.iterdir()) == [".lock", *NAMES, "sweep.json", "sweep.yaml"]
    assert OmegaConf.load(sweep_dir / "sweep.yaml").sweep.algo.lr == list(RATES)
    for name, lr in zip(NAMES, RATES):
        run = sweep_dir / name
        for file in ("config.yaml", "metrics.csv", "updates.csv", "summary.json"):
            assert (run / file).is_file(), (name, file)
        cfg = OmegaConf.load(run / "config.yaml")
        assert cfg.algo.lr == lr and not cfg.sweep and cfg.num_seeds == 2
        assert [s for s, _ in checkpoint.completed(run)] == [1000, 2000]
    # experiments.plot and experiments.table read the sweep's folder as its runs, named by what differs;
    # experiments.reproduce reads a variant as any run
    assert labels(find_runs([str(sweep_dir)])) == ["cartpole/dqn lr=0.001", "cartpole/dqn lr=0.003"]
    data = reproduce.load_run_data(sweep_dir / NAMES[1], "cartpole", "lr=0.003", episodes=10)
    assert data.num_seeds == 2 and np.all(np.isfinite(data.final())) and "loss" in data.updates


def test_resume_the_whole_sweep_or_one_variant(runs, tmp_path):
    """The sweep stopped at 2000; continued to 3000 as a whole (with logger=tensorboard: each variant its own
    events, equal to its CSVs), or one variant alone, it is the 3000-step run."""
    base, _, alone = runs
    logger = ["logger=tensorboard"] if HAVE_TENSORBOARD else []
    resumed = train_sweep(None, compose_config([f"resume={base / 'sweep'}", "total_steps=3000", *logger]),
                          tmp_path / "all", progress=False)
    one = train(None, compose_config([f"resume={base / 'sweep' / NAMES[1]}", "total_steps=3000"]), tmp_path / "one",
                progress=False)
    cases = [(resumed[0], tmp_path / "all" / NAMES[0], 0), (resumed[1], tmp_path / "all" / NAMES[1], 1),
             (one, tmp_path / "one", 1)]
    for result, run, rate in cases:
        for a, b in zip(leaves(result.state), leaves(alone[rate].state), strict=True):
            np.testing.assert_array_equal(a, b)
        for file in ("metrics.csv", "updates.csv"):
            assert read(run / file) == read(base / f"alone_{RATES[rate]}" / file), (run, file)
    assert OmegaConf.load(tmp_path / "all" / NAMES[0] / "config.yaml").resume == str(base / "sweep" / NAMES[0])
    for name in NAMES if HAVE_TENSORBOARD else ():  # the carried-over rows too, as for a resumed run alone
        assert tensorboard_series(tmp_path / "all" / name, 2) == as_float32(csv_series(tmp_path / "all" / name)), name
    assert not (tmp_path / "all" / "tensorboard").exists() and not (tmp_path / "one" / "tensorboard").exists()


@pytest.mark.parametrize("overrides, message", [
    (["sweep.algo.hidden=[32,64]"], r"algo.hidden shapes the compiled program .*use --multirun instead: "
                                    r"python -m experiments.run --multirun algo.hidden=32,64"),
    (["sweep.algo.batch_size=[16,32]"], r"algo.batch_size shapes the compiled program"),
    (["algo=pdqn", "sweep.algo.action_selection=[mev,logvar]"], r"algo.action_selection shapes the compiled program"),
    (["sweep.total_steps=[1000,2000]"], r"only the algo's numeric hyperparameters .* --multirun total_steps=1000,2000"),
    (["sweep.algo.max_grad_norm=[null,1.0]"], r"null switches algo.max_grad_norm's code path"),
    (["sweep.algo.lr=0.01"], r"sweep.algo.lr must be a list of values"),
    (["sweep.algo.lr=[0.01,0.01]"], r"repeats a value"),
    (["sweep.algo.beta=[0.1,0.2]"], r"algo=dqn has no key 'beta'"),
    (["sweep.algo.tau=[0.5,0]"], r"sweep variant 1-tau=0: algo.tau must be a number in \(0, 1\], got 0"),
])
def test_what_cannot_be_swept_is_refused_before_anything_runs(monkeypatch, overrides, message):
    monkeypatch.setattr(importlib.import_module("possjax.train"), "_programs",
                        lambda *_: pytest.fail("a program was built for a refused sweep"))
    with pytest.raises(ConfigError, match=message):
        train_sweep(None, compose_config(TINY + ["total_steps=2000", *overrides]), progress=False)


def test_grid_order_names_and_the_plain_train_refusal():
    cfg = compose_config(["sweep.algo.lr=[0.001,0.0003]", "sweep.algo.tau=[0.05,0.01]"])
    grid = variants(cfg)
    assert [v.name for v in grid] == ["0-lr=0.001,tau=0.05", "1-lr=0.001,tau=0.01", "2-lr=0.0003,tau=0.05",
                                      "3-lr=0.0003,tau=0.01"]
    assert [(v.cfg.algo.lr, v.cfg.algo.tau) for v in grid] == [(0.001, 0.05), (0.001, 0.01), (0.0003, 0.05),
                                                              (0.0003, 0.01)]
    with pytest.raises(ConfigError, match="run it with possjax.train_sweep"):
        train(None, cfg, progress=False)


def test_cli_refuses_a_shape_changing_sweep_in_one_line(tmp_path):
    out = subprocess.run([sys.executable, "-m", "experiments.run", "sweep.algo.layers=[1,2]",
                          f"hydra.run.dir={tmp_path / 'refused'}"], capture_output=True, text=True, cwd=ROOT,
                         env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert out.returncode == 2
    assert out.stderr.strip().splitlines() == [
        "error: sweep.algo.layers: algo.layers shapes the compiled program or picks its code path (sizes, layer "
        "counts, schedules, action rules, losses: anything but a number used in arithmetic), so its values cannot "
        "share one program; use --multirun instead: python -m experiments.run --multirun algo.layers=1,2."]
    assert not (tmp_path / "refused").exists()
