"""experiments/tune.py: an Optuna study whose trials train as the lanes of one compiled program.

A tiny CartPole DQN study (4 trials, 2 lanes a batch, 2 seeds a trial: 4 lanes, 3,000 env steps): each trial's
score is the score of its config trained alone; a study killed (SIGKILL) in the middle of a batch's training, then
given the same command, ends with the same trials and scores, its stopped batch continued from its checkpoints and
its files bit for bit those of the study that was not stopped; and the command lines the tuner refuses, with their
reasons.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import yaml

optuna = pytest.importorskip("optuna")

from possjax.experiments import tune  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
RUN = ["env=cartpole", "algo=dqn", "num_seeds=2", "total_steps=3000", "log_every=1000", "eval_every=1000",
       "eval_episodes=2", "algo.learning_starts=1000", "algo.buffer_size=5000", "algo.batch_size=64",
       "checkpoint_every=1000"]
STUDY = ["name=tiny", "trials=4", "lanes=2", "space.algo.lr=log:1e-4:1e-2", "space.algo.tau=0.001:0.1",
         "progress=false", *RUN]


def trials_of(folder: Path, name: str = "tiny") -> list:
    study = optuna.load_study(study_name=name, storage=f"sqlite:///{folder / name / 'study.db'}")
    return study.get_trials(deepcopy=False)


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """The tiny study, trained without a stop (in this process): its folder."""
    out = tmp_path_factory.mktemp("tune")
    result = tune.tune(tune.parse([*STUDY, f"out={out}", f"tuned_dir={out / 'tuned'}", "compile_cache=null"]))
    assert result["best"] is not None
    return out


def test_each_trial_scores_what_its_config_scores_alone(study, tmp_path):
    import possjax

    trials = trials_of(study)
    assert [t.state.name for t in trials] == ["COMPLETE"] * 4
    assert len({(t.params["algo.lr"], t.params["algo.tau"]) for t in trials}) == 4  # four configs, not one
    options = tune.parse([*STUDY, f"out={study}"])
    cfg = possjax.compose_config(RUN)
    space = tune.check_space(options, cfg)
    for trial in (trials[0], trials[3]):  # a lane of each batch
        alone = tmp_path / f"alone-{trial.number}"
        possjax.train(None, tune.trial_config(cfg, space, trial.params), run_dir=alone, progress=False)
        assert tune.score(alone, cfg, options.objective) == trial.value
        lane = study / "tiny" / trial.user_attrs["run_dir"]
        assert (lane / "eval.csv").read_bytes() == (alone / "eval.csv").read_bytes()
        assert (lane / "metrics.csv").read_bytes() == (alone / "metrics.csv").read_bytes()


def test_the_study_writes_its_best_config_plots_and_table(study):
    trials = trials_of(study)
    best = max(trials, key=lambda t: t.value)
    for path in (study / "tiny" / "best.yaml", study / "tuned" / "tiny.yaml"):
        text = path.read_text()
        assert text.startswith("# @package _global_\n")
        assert yaml.safe_load(text) == {"algo": {"lr": best.params["algo.lr"], "tau": best.params["algo.tau"]}}
        assert f"trial {best.number}, score {best.value:.6g}" in text
    for png in ("history.png", "importance.png"):
        assert (study / "tiny" / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rows = (study / "tiny" / "trials.csv").read_text().splitlines()
    assert rows[0] == "number,state,value,algo.lr,algo.tau,run_dir,failed"
    assert [r.split(",")[5] for r in rows[1:]] == ["batch-0000/trial-0000", "batch-0000/trial-0001",
                                                    "batch-0001/trial-0002", "batch-0001/trial-0003"]


def test_the_same_command_again_trains_nothing_more(study):
    before = (study / "tiny" / "batch-0001" / "trial-0003" / "metrics.csv").stat().st_mtime_ns
    result = tune.tune(tune.parse([*STUDY, f"out={study}", f"tuned_dir={study / 'tuned'}", "compile_cache=null"]))
    assert len(trials_of(study)) == 4 and result["best"][0] == max(trials_of(study), key=lambda t: t.value).number
    assert (study / "tiny" / "batch-0001" / "trial-0003" / "metrics.csv").stat().st_mtime_ns == before


KILLED = """
import os, signal, sys
import possjax.checkpoint as checkpoint
from possjax.experiments import tune

save, saved = checkpoint.save, []

def save_then_die(run_dir, step, *args, **kwargs):  # SIGKILL once both lanes of batch 1 have saved step 1000
    path = save(run_dir, step, *args, **kwargs)
    if "batch-0001" in str(run_dir):
        saved.append(step)
        if saved == [1000, 1000]:
            os.kill(os.getpid(), signal.SIGKILL)
    return path

checkpoint.save = save_then_die
tune.main(sys.argv[1:])
"""


def test_a_killed_study_continues_to_the_same_trials_and_scores(study, tmp_path, capsys):
    """kill -9 while batch 1 trains, after its lanes' checkpoints of step 1000: the same command again (here in this
    process, whose compiled programs the study above made) continues that batch from them and ends with the
    uninterrupted study's trials, scores and files."""
    argv = [*STUDY, f"out={tmp_path}", f"tuned_dir={tmp_path / 'tuned'}", "compile_cache=null"]
    (tmp_path / "killed.py").write_text(textwrap.dedent(KILLED))
    first = subprocess.run([sys.executable, str(tmp_path / "killed.py"), *argv], cwd=ROOT,
                           env={**os.environ, "PYTHONPATH": str(ROOT)}, capture_output=True, text=True, timeout=300)
    assert first.returncode == -signal.SIGKILL, first.stderr[-3000:]
    assert [t.state.name for t in trials_of(tmp_path)] == ["COMPLETE", "COMPLETE", "RUNNING", "RUNNING"]
    lane = tmp_path / "tiny" / "batch-0001" / "trial-0002"
    assert sorted(p.name for p in (lane / "checkpoints").iterdir()) == ["step_0000001000"]

    tune.main(argv)
    assert "best: trial" in capsys.readouterr().out
    done, reference = trials_of(tmp_path), trials_of(study)
    assert [(t.state.name, t.params, t.value) for t in done] == [(t.state.name, t.params, t.value) for t in reference]
    for trial in reference:
        for name in ("eval.csv", "metrics.csv", "updates.csv"):
            where = trial.user_attrs["run_dir"]
            assert (tmp_path / "tiny" / where / name).read_bytes() == (study / "tiny" / where / name).read_bytes()
    assert yaml.safe_load((tmp_path / "tuned" / "tiny.yaml").read_text()) == yaml.safe_load(
        (study / "tuned" / "tiny.yaml").read_text())


@pytest.mark.parametrize("args, message", [
    (["space.algo.nosuch=0:1"], "algo=dqn has no key 'nosuch'"),
    (["space.algo.hidden=16:256"], "hidden shapes the compiled program or picks its code path"),
    (["space.env.name=[cartpole]"], "only the algo's hyperparameters are searched"),
    (["space.algo.lr=1e-2:1e-4"], "LOW must be below HIGH"),
    (["space.algo.lr=log:0:1e-2"], "a log range needs LOW > 0"),
    (["space.algo.lr=-1:1e-2"], "-1.0 is out of range"),
    (["space.algo.lr=log:1e-4:1e-2", "objective=loss:0.1"], "the metric is one of eval, train"),
    (["space.algo.lr=log:1e-4:1e-2", "objective=eval:0"], "the window is a fraction of the budget in (0, 1]"),
    (["space.algo.lr=log:1e-4:1e-2", "total_episodes=20"], "objective=eval needs a budget of total_steps"),
    (["space.algo.lr=log:1e-4:1e-2", "eval_every=0"], "eval_every=0 makes none"),
    (["space.algo.lr=log:1e-4:1e-2", "sweep.algo.tau=[0.1]"], "sweep.* and resume= are the tuner's to set"),
    (["space.algo.lr=log:1e-4:1e-2", "lanes=0"], "lanes=0: at least 1"),
    (["space.algo.lr=log:1e-4:1e-2", "storage=notadatabase"], "storage=notadatabase: not a database Optuna can open"),
    (["algo=ensemble", "space.algo.resample_patience=2:6"], "reads resample_patience only with algo.resample_below set"),
    (["space.algo.lr=log:1e-4:1e-2", "+algo.tpyo=3"], "algo.tpyo is not a config key of algo=dqn"),
    (["space.algo.lr=log:1e-4:1e-2", "env=hopper"], "algo=dqn needs a discrete action space"),
])
def test_refusals_say_why(args, message, tmp_path):
    argv = ["name=refused", f"out={tmp_path}", "progress=false", "lanes=2", *RUN, *args]
    with pytest.raises(tune.TuneError) as refused:
        tune.tune(tune.parse(argv))
    assert message in str(refused.value)
    assert not (tmp_path / "refused" / "study.db").exists()


def test_a_study_given_another_search_refuses_it(study):
    argv = [*STUDY, f"out={study}", "compile_cache=null", "space.algo.tau=0.001:0.2"]
    with pytest.raises(tune.TuneError, match="tunes something else"):
        tune.tune(tune.parse(argv))


def test_a_key_that_shapes_the_program_groups_the_trials():
    """`space.algo.hidden=[32,64]`: a batch's trials by their hidden size, one sweep (program) per group; the group's
    trials keep their own rates (the lanes)."""
    import possjax

    cfg = possjax.compose_config(RUN)
    options = tune.parse(["name=g", "space.algo.hidden=[32,64]", "space.algo.lr=log:1e-4:1e-2", *RUN])
    space = tune.check_space(options, cfg)
    assert [(p.name, p.traced) for p in space] == [("hidden", False), ("lr", True)]
    trials = [optuna.trial.create_trial(params={"algo.hidden": h, "algo.lr": lr}, value=0.0,
                                        distributions={p.key: p.distribution() for p in space})
              for h, lr in [(64, 1e-3), (32, 2e-3), (64, 3e-3)]]
    grouped = tune.groups(trials, space)
    assert {k: [t.params["algo.lr"] for t in v] for k, v in grouped.items()} == {"hidden=64": [1e-3, 3e-3],
                                                                                   "hidden=32": [2e-3]}
    assert [tune.trial_config(cfg, space, t.params).algo.hidden for t in grouped["hidden=64"]] == [64, 64]
