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

Before the training loop (imports, config checks, the state's set-up, the first
compile, which takes minutes for MJX programs) and after it there is nothing to
checkpoint: from the moment the CLI starts (or `train`, with a run directory), a
stop signal there stops the process at once (`StopGuard`), with one line and
`PREEMPTED_EXIT_CODE` (from Python, `train` raises `Preempted` with no checkpoint).
What is on disk then is what a kill at that moment leaves, which the same command
started again takes up (`possjax.rundir`: the lock dies with the process).

Started again into the same run directory with the same config (what a requeued
job does), the run continues from that checkpoint by itself (`possjax.train`).
SIGINT (Ctrl-C) keeps Python's meaning, KeyboardInterrupt; a signal the process
ignores stays ignored.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
from pathlib import Path
from typing import Callable

STOP_SIGNALS = (signal.SIGTERM, signal.SIGUSR1, signal.SIGUSR2)
# EX_TEMPFAIL of sysexits.h, "try again later": a requeue wrapper tells it apart from an error (1), a refused
# config (2) and Ctrl-C (130).
PREEMPTED_EXIT_CODE = 75
# How long the main thread may take to run a signal's Python handler. Python runs handlers between bytecodes,
# so a main thread that takes longer is inside one long C call (XLA compiling): the process is stopped from the
# watching thread instead, which is as safe as a kill at that moment and far sooner than the compile's end.
GRACE_SECONDS = 2.0
# When a stop signal outside the training loop came, as the line it gets says it.
BEFORE = "before training began, with nothing to save"
AFTER = "after training (its last checkpoint written), before the run had written all its results"


class Preempted(Exception):
    """A stop signal ended the run after a checkpoint of `step` was written (`checkpoints`, one per variant).
    Before (or after) the training loop there is none: `step` is None and `checkpoints` empty."""

    def __init__(self, signal_name: str, step: int | None, checkpoints: list[Path], when: str = ""):
        self.signal_name, self.step, self.checkpoints = signal_name, step, checkpoints
        if not checkpoints:
            super().__init__(f"stopped by {signal_name} {when or BEFORE}")
            return
        where = checkpoints[0] if len(checkpoints) == 1 else ", ".join(map(str, checkpoints))
        super().__init__(f"stopped by {signal_name} at env step {step}; checkpoint written: {where}")


class StopSignals:
    """Holds the stop signals that arrive while a run trains (see the module docstring)."""

    def __init__(self):
        self.received: int | None = None
        self._previous: dict[int, object] = {}  # the handler a signal is handed to
        self._restore: dict[int, object] = {}  # the handler put back at the end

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
            self._restore[sig] = previous
            # under a StopGuard, the handler the signal had before the guard
            self._previous[sig] = _GUARD.original(sig) if _GUARD is not None and _GUARD.holds(previous) else previous
            signal.signal(sig, self._note)

    def restore(self) -> None:
        for sig, previous in self._restore.items():
            signal.signal(sig, previous if previous is not None else signal.SIG_DFL)
        self._previous, self._restore = {}, {}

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
    if _GUARD is not None:
        _GUARD.trained = True  # the loop ended: a stop signal now comes after it


class StopGuard:
    """The stop signals outside the training loop. Each gets one line on stderr, then

    - with `exit_code` (a command line's guard): the process ends with it at once (`os._exit`: an exception
      raised from a handler can be swallowed, e.g. by a garbage-collector callback, and before the loop a kill
      loses nothing; the run directory's lock dies with the process);
    - without (`train`'s own, from Python): `train` raises `Preempted` with no checkpoint; if that does not end
      `train` within `GRACE_SECONDS` (an `except Exception` on the way took it), the process ends as above.

    A signal that had a Python handler before (submitit's) is handed to it instead. While the main thread is
    inside one long C call, which defers every Python handler until it returns, a thread woken by the signal
    (`signal.set_wakeup_fd`) ends the process after `GRACE_SECONDS`. `advice` is added to the line (what to do
    next); `cleanups` run before the process ends.
    """

    def __init__(self, exit_code: int | None = None, advice: str = "", originals: dict | None = None):
        self.exit_code, self.advice, self.trained = exit_code, advice, False
        self.cleanups: list[Callable[[], None]] = []
        self._originals: dict[int, object] = {}
        self._given = dict(originals or {})  # handlers that were there before an earlier stand-in (experiments.run)
        self._arrived = self._handled = 0
        self._installed = False
        self._wakeup: tuple[int, int] | None = None

    def holds(self, handler) -> bool:
        return handler == self._handler

    def original(self, sig: int):
        return self._originals.get(sig)

    def stopped(self, signum: int) -> Preempted:
        return Preempted(signal.Signals(signum).name, None, [], when=AFTER if self.trained else BEFORE)

    def line(self, signum: int) -> str:
        return f"{self.stopped(signum)}{self.advice}"

    def install(self) -> None:
        for sig in STOP_SIGNALS:
            previous = self._given.get(sig, signal.getsignal(sig))
            if previous is signal.SIG_IGN or signal.getsignal(sig) is signal.SIG_IGN:
                continue
            self._originals[sig] = previous
            signal.signal(sig, self._handler)
        self._installed = True
        read, write = os.pipe()
        os.set_blocking(write, False)
        previous = signal.set_wakeup_fd(write, warn_on_full_buffer=False)
        if previous != -1:  # another's (an asyncio loop's): left to it, and no watching thread
            signal.set_wakeup_fd(previous)
            os.close(read)
            os.close(write)
            return
        self._wakeup = read, write
        threading.Thread(target=self._watch, args=(read,), name="possjax-stop-signals", daemon=True).start()

    def uninstall(self) -> None:
        self._installed = False
        for sig, previous in self._originals.items():
            if self.holds(signal.getsignal(sig)):
                signal.signal(sig, previous if previous is not None else signal.SIG_DFL)
        self._originals = {}
        if self._wakeup is not None:
            signal.set_wakeup_fd(-1)
            os.close(self._wakeup[1])  # the watching thread reads the end of the pipe and returns
            self._wakeup = None

    def _handler(self, signum, frame) -> None:
        self._handled += 1
        previous = self._originals.get(signum)
        if callable(previous):  # e.g. submitit's: requeue the job (it exits), or ignore the signal
            print(f"{signal.Signals(signum).name} {'after' if self.trained else 'before'} training: handing the "
                  f"signal to {getattr(previous, '__qualname__', previous)}", file=sys.stderr, flush=True)
            previous(signum, frame)
            return
        if self.exit_code is None:
            raise self.stopped(signum)
        self._stop(signum)

    def _watch(self, read: int) -> None:
        try:
            while True:
                data = os.read(read, 64)
                if not data:
                    return
                for signum in data:
                    if signum in STOP_SIGNALS and self.holds(signal.getsignal(signum)) \
                            and not callable(self._originals.get(signum)):
                        self._arrived += 1
                        # not handled: the main thread is in a C call; handled from Python: train must end
                        if not _within(GRACE_SECONDS, lambda: self._handled >= self._arrived) or (
                                not _within(GRACE_SECONDS, lambda: not self._installed)):
                            self._stop(signum)
        finally:
            os.close(read)

    def _stop(self, signum: int) -> None:
        if not self._installed:
            return
        print(self.line(signum), file=sys.stderr, flush=True)
        for cleanup in self.cleanups:
            try:
                cleanup()
            except Exception:  # noqa: BLE001 - the process is stopping: nothing more to do about it
                pass
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(Exception):
                stream.flush()
        os._exit(self.exit_code if self.exit_code is not None else PREEMPTED_EXIT_CODE)


def _within(seconds: float, condition: Callable[[], bool]) -> bool:
    """Whether `condition` holds within `seconds` (polled)."""
    wait = threading.Event()
    for _ in range(int(seconds / 0.02) + 1):
        if condition():
            return True
        wait.wait(0.02)
    return condition()


_GUARD: StopGuard | None = None  # the process's, while one is installed


@contextlib.contextmanager
def guarded(exit_code: int | None = None, advice: str = "", originals: dict | None = None,
            enabled: bool = True):
    """A StopGuard for the block (in the main thread only), or the one already installed (a command line's,
    which `train` inside it keeps)."""
    global _GUARD
    if _GUARD is not None or not enabled or threading.current_thread() is not threading.main_thread():
        yield _GUARD
        return
    guard = _GUARD = StopGuard(exit_code, advice, originals)
    guard.install()
    try:
        yield guard
    finally:
        guard.uninstall()
        _GUARD = None
