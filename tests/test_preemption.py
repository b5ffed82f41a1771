"""Preemption as a cluster does it: a real SIGTERM (mid-chunk, and during a save) and a submitit job whose
preemption is simulated with the signal submitit's own `_interrupt` sends. Each stopped run, started again into
its directory with the same config, ends byte-identical to the same run made without a stop.

Before, SIGTERM ended a run at once (exit 143, no message, no checkpoint): everything since the last checkpoint
was lost, and a requeued job did not continue by itself.
"""

import filecmp
import importlib.util
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import chex
import pytest

from possjax import checkpoint, compose_config, train
from possjax.preemption import PREEMPTED_EXIT_CODE

ROOT = Path(__file__).resolve().parent.parent
# seed=7: the same key as test_faults.py's runs (PRNGKey(7)), so the same compiled programs; 100,000 steps: the
# signal (sent at step 12,000) must come while the run still trains, a few seconds later
RUN = ["env=cartpole", "algo=dqn", "seed=7", "log_every=1000", "eval_every=5000", "eval_episodes=2",
       "algo.learning_starts=1000", "algo.buffer_size=5000", "algo.batch_size=64", "total_steps=100000",
       "checkpoint_every=10000"]
FILES = ("config.yaml", "metrics.csv", "eval.csv", "updates.csv")


def start(args, cwd=ROOT) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen([sys.executable, "-m", "experiments.run", *args], cwd=cwd, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def messages(stderr: str) -> list[str]:
    return [line for line in stderr.replace("\r", "\n").splitlines() if line.strip() and "step/s" not in line
            and "%|" not in line]


def last_step(run_dir: Path) -> int:
    try:
        return int((run_dir / "metrics.csv").read_text().strip().splitlines()[-1].split(",")[0])
    except (OSError, IndexError, ValueError):
        return 0


def wait_for(condition, proc, timeout=240):
    deadline = time.time() + timeout
    while not condition() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.01)
    assert proc.poll() is None, f"the run ended before the signal: {proc.communicate()}"


def assert_same_run(run_dir: Path, alone: Path, alone_state):
    for name in FILES:
        assert (run_dir / name).exists() == (alone / name).exists(), name
        assert not (alone / name).exists() or filecmp.cmp(run_dir / name, alone / name, shallow=False), name
    _, path = checkpoint.latest(run_dir)
    restored = checkpoint.restore(path, alone_state)
    chex.assert_trees_all_equal(alone_state, restored, strict=True)


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    """The run made without a stop (in this process: the CLI's numbers, tests/test_faults.py shows)."""
    alone = tmp_path_factory.mktemp("alone") / "run"
    result = train(None, compose_config(RUN), alone, progress=False)
    return alone, result.state


def test_sigterm_mid_chunk_checkpoints_and_the_same_command_continues(uninterrupted, tmp_path):
    run_dir = tmp_path / "run"
    args = [*RUN, f"hydra.run.dir={run_dir}"]
    proc = start(args)
    wait_for(lambda: last_step(run_dir) >= 12000, proc)  # training, between checkpoints 10,000 and 20,000
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == PREEMPTED_EXIT_CODE, err
    [message] = messages(err)
    step, path = checkpoint.latest(run_dir)
    assert step >= 12000, (message, checkpoint.completed(run_dir))  # the chunk under way when the signal came
    assert message == (f"stopped by SIGTERM at env step {step}, after writing {path}. Started again into {run_dir} "
                       "with the same config (as a requeued job is), the run continues from there; or continue it "
                       f"with: python -m experiments.run resume={run_dir}")
    again = start(args)  # what a requeued job does: the same command, the same directory
    out, err = again.communicate(timeout=300)
    assert again.returncode == 0, err
    assert_same_run(run_dir, *uninterrupted)


def test_sigterm_during_a_save_completes_it_and_continues_from_it(uninterrupted, tmp_path):
    run_dir = tmp_path / "run"
    args = [*RUN, "checkpoint_every=1000", f"hydra.run.dir={run_dir}"]  # a save after every chunk
    proc = start(args)
    saving = None

    def a_save_under_way():
        nonlocal saving
        complete = {path for _, path in checkpoint.completed(run_dir)}
        written = sorted(checkpoint.checkpoint_dir(run_dir).glob("step_*"))
        saving = next((p for p in written if p not in complete), None) if complete else None
        return saving is not None

    wait_for(a_save_under_way, proc)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == PREEMPTED_EXIT_CODE, err
    step, path = checkpoint.latest(run_dir)
    assert path == saving, err  # the save under way was finished, not lost, and the run stopped right after it
    assert len(messages(err)) == 1 and f"after writing {path}." in messages(err)[0]
    again = start([*RUN, f"hydra.run.dir={run_dir}"])  # a schedule key may change, as on resume
    _, err = again.communicate(timeout=300)
    assert again.returncode == 0, err
    assert_same_run(run_dir, *uninterrupted)


@pytest.mark.skipif(importlib.util.find_spec("hydra_plugins.hydra_submitit_launcher") is None,
                    reason="needs hydra-submitit-launcher (pip install -e '.[launchers]')")
def test_submitit_job_preempted_is_requeued_and_continues(uninterrupted, tmp_path):
    """submitit's local executor is a rehearsal of Slurm: SIGUSR2 (what `LocalJob._interrupt` sends, and Slurm
    with submitit's --signal) makes submitit checkpoint the job and requeue it; possjax first finishes its chunk
    and writes a checkpoint, and the requeued job continues from it in its own directory."""
    sweep_dir = tmp_path / "multirun"
    proc = start(["--multirun", "hydra/launcher=submitit_local", *RUN, f"hydra.sweep.dir={sweep_dir}"])
    run_dir = sweep_dir / "0-cartpole-dqn"
    wait_for(lambda: last_step(run_dir) >= 12000, proc)
    job = int((run_dir / ".lock").read_text())  # the job's process holds the run directory
    os.kill(job, signal.SIGUSR2)
    out, err = proc.communicate(timeout=400)
    assert proc.returncode == 0, err
    logs = "".join(p.read_text() for p in sorted((sweep_dir / ".submitit").rglob("*_log.*")))  # .err and .out
    assert "SIGUSR2 at env step" in logs and "Requeued job" in logs, logs[-3000:]
    assert_same_run(run_dir, *uninterrupted)


# ------------------------------------------------ a stop signal before the training loop (nothing to checkpoint)

TINY = ["env=cartpole", "algo=dqn", "num_seeds=1", "total_steps=2000", "log_every=1000", "eval_every=0",
        "checkpoint_every=0", "algo.learning_starts=500"]
# The CLI with a hook that sends a stop signal at one point before the loop: "compile", 0.1 s into XLA's first
# compile (with a grace of 0.2 s the stuck main thread is stopped from the watching thread), or "claimed", once
# the run directory is claimed (.lock and config.yaml written) and the loop has not begun.
HOOKED = """
import os, signal, sys, threading
where, marker = sys.argv.pop(1), sys.argv.pop(1)
import jax.stages
from possjax import logs, preemption
preemption.GRACE_SECONDS = 0.2
if where == "compile":
    compile = jax.stages.Lowered.compile
    def compile_interrupted(self, *args, **kwargs):
        threading.Timer(0.1, os.kill, (os.getpid(), signal.SIGUSR1)).start()
        compiled = compile(self, *args, **kwargs)
        open(marker, "w").close()  # the compile ran to its end and the process went on
        return compiled
    jax.stages.Lowered.compile = compile_interrupted
else:
    def claimed(self, histories):
        os.kill(os.getpid(), signal.SIGUSR2)
        open(marker, "w").close()
    logs.SweepLog.carry_over = claimed
from possjax.experiments.run import main
main()
"""


def caught_signals(pid: int) -> int:
    """The process's mask of signals with a handler (/proc/PID/status, SigCgt)."""
    with open(f"/proc/{pid}/status") as f:
        return int(next(line for line in f if line.startswith("SigCgt:")).split()[1], 16)


def test_a_stop_signal_before_the_loop_is_one_line_and_exit_75_and_the_same_command_starts_again(tmp_path):
    """From the CLI's first lines to the loop: imports, the first compile, and a claimed run directory. Before,
    each exited 143, 138 or 140 with no message (the handlers came with the loop)."""
    run_dir, marker = tmp_path / "run", tmp_path / "went_on"
    # a compile cache of the test's own: the interrupted compile writes nothing, the last two share one
    args = [*TINY, f"compile_cache={tmp_path / 'xla'}", f"hydra.run.dir={run_dir}"]
    again = "the same command (as a requeued job is) starts the run again."
    env = {**os.environ, "PYTHONPATH": str(ROOT)}

    proc = start(args)  # importing: the CLI's first lines hold the signals
    deadline = time.time() + 30
    while not caught_signals(proc.pid) & (1 << (signal.SIGTERM - 1)) and time.time() < deadline:
        time.sleep(0.005)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == PREEMPTED_EXIT_CODE, err
    assert err.splitlines() == [f"stopped by SIGTERM before training began, with nothing to save; {again}"]
    assert not run_dir.exists()

    for where, name in (("compile", "SIGUSR1"), ("claimed", "SIGUSR2")):
        out = subprocess.run([sys.executable, "-c", HOOKED, where, str(marker), *args], cwd=ROOT, env=env,
                             capture_output=True, text=True, timeout=300)
        assert out.returncode == PREEMPTED_EXIT_CODE, (where, out.stderr)
        assert messages(out.stderr) == [f"stopped by {name} before training began, with nothing to save; {again}"]
        assert not marker.exists(), where  # stopped there, not after the compile or the claim
        if where == "compile":
            assert not run_dir.exists()  # Hydra's empty directory is not left behind
        else:
            assert (run_dir / ".lock").exists() and (run_dir / "config.yaml").exists()

    proc = start(args)  # the same command: the stopped run's directory does not stand in its way
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    assert json.loads((run_dir / "summary.json").read_text())["env_steps_per_seed"] == 2000


def test_train_raises_preempted_with_nothing_saved_before_the_loop(tmp_path, monkeypatch):
    """From Python, a stop signal before the loop is `Preempted` with no checkpoint; the same call continues."""
    from possjax import Preempted, logs

    cfg = compose_config(RUN[:-2] + ["total_steps=2000", "checkpoint_every=1000"])
    carry_over = logs.SweepLog.carry_over
    monkeypatch.setattr(logs.SweepLog, "carry_over", lambda self, h: os.kill(os.getpid(), signal.SIGTERM))
    with pytest.raises(Preempted, match="^stopped by SIGTERM before training began, with nothing to save$") as err:
        train(None, cfg, tmp_path / "run", progress=False)
    assert err.value.step is None and err.value.checkpoints == []
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # the handlers are given back
    monkeypatch.setattr(logs.SweepLog, "carry_over", carry_over)
    assert train(None, cfg, tmp_path / "run", progress=False).summary["env_steps_per_seed"] == 2000


def test_the_installed_command_holds_the_stop_signals_while_possjax_imports():
    """possjax-run (the installed script) imports possjax before its own first line; possjax's first lines hold the
    signals for it. Before, a SIGTERM in those seconds ended it with 143 and no message."""
    code = "import sys; sys.argv[0] = '/venv/bin/possjax-run'; import possjax; print('imported', flush=True)"
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)},
                            text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 60
    while not caught_signals(proc.pid) & (1 << (signal.SIGTERM - 1)):
        assert time.monotonic() < deadline and proc.poll() is None, "the signal was never held"
        time.sleep(0.005)
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 75 and "imported" not in out, (proc.returncode, out, err)
    assert messages(err) == ["stopped by SIGTERM before training began, with nothing to save; the same command (as a "
                             "requeued job is) starts the run again."]
