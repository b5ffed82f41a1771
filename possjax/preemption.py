"""Stopping a run cleanly on the signals a cluster sends before it kills a job.

Slurm ends a job at its time limit, and preempts one, with SIGTERM (or the signal
the job asked for with `--signal`, SIGUSR1/SIGUSR2; submitit uses SIGUSR2) and,
after a grace period, SIGKILL. While a run with a run directory trains, these
signals only set a flag: the compiled chunk under way finishes (a chunk is
`log_every` env steps, seconds), a checkpoint of that step is written, and then

- if the signal had a Python handler before the run (submitit's, which asks the
  launcher for a checkpoint and requeues the job), that handler is called: it
  requeues and exits, or returns, and the run trains on;
- otherwise `train` raises `Preempted`, and the CLI exits with `PREEMPTED_EXIT_CODE`
  after one line that names the checkpoint.

Started again into the same run directory with the same config (what a requeued
job does), the run continues from that checkpoint by itself (`possjax.train`).
SIGINT (Ctrl-C) keeps Python's meaning, KeyboardInterrupt; a signal the process
ignores stays ignored.
"""

from __future__ import annotations

import contextlib
import signal
import sys
import threading
from pathlib import Path

STOP_SIGNALS = (signal.SIGTERM, signal.SIGUSR1, signal.SIGUSR2)
# EX_TEMPFAIL of sysexits.h, "try again later": a requeue wrapper tells it apart from an error (1), a refused
# config (2) and Ctrl-C (130).
PREEMPTED_EXIT_CODE = 75


class Preempted(Exception):
    """A stop signal ended the run after a checkpoint of `step` was written (`checkpoints`, one per variant)."""

    def __init__(self, signal_name: str, step: int, checkpoints: list[Path]):
        self.signal_name, self.step, self.checkpoints = signal_name, step, checkpoints
        where = checkpoints[0] if len(checkpoints) == 1 else ", ".join(map(str, checkpoints))
        super().__init__(f"stopped by {signal_name} at env step {step}; checkpoint written: {where}")


class StopSignals:
    """Holds the stop signals that arrive while a run trains (see the module docstring)."""

    def __init__(self):
        self.received: int | None = None
        self._previous: dict[int, object] = {}

    @property
    def pending(self) -> bool:
        return self.received is not None

    def _note(self, signum, _frame) -> None:
        self.received = signum

    def install(self) -> None:
        for sig in STOP_SIGNALS:
            previous = signal.getsignal(sig)
            if previous is signal.SIG_IGN:
                continue  # the process was told to ignore it (e.g. nohup-like launchers)
            self._previous[sig] = previous
            signal.signal(sig, self._note)

    def restore(self) -> None:
        for sig, previous in self._previous.items():
            signal.signal(sig, previous if previous is not None else signal.SIG_DFL)
        self._previous = {}

    def handle(self, step: int, checkpoints: list[Path]) -> None:
        """After the checkpoint of `step`: hand the signal to the handler it had before, or raise Preempted."""
        signum, self.received = self.received, None
        previous = self._previous.get(signum)
        name = signal.Signals(signum).name
        if callable(previous):  # e.g. submitit: checkpoint the job and requeue it (it exits), or ignore the signal
            print(f"{name} at env step {step}: wrote {checkpoints[0] if len(checkpoints) == 1 else checkpoints}; "
                  f"handing the signal to {getattr(previous, '__qualname__', previous)}", file=sys.stderr, flush=True)
            signal.signal(signum, previous)
            try:
                previous(signum, None)
            finally:
                signal.signal(signum, self._note)
            return
        raise Preempted(name, step, checkpoints)


@contextlib.contextmanager
def stop_signals(enabled: bool = True):
    """The stop signals held for the duration of the block (in the main thread only; elsewhere none are)."""
    stops = StopSignals()
    if enabled and threading.current_thread() is threading.main_thread():
        stops.install()
    try:
        yield stops
    finally:
        stops.restore()
