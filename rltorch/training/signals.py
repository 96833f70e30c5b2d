"""Stopping on a scheduler's signal: SIGTERM, SIGUSR1 or SIGUSR2 (submitit's own) during a run.

The handler only notes the signal; the trainer acts on it at the next batch boundary, once the
batch's updates and due hooks are done: it flushes TensorBoard and the tracker, writes the
checkpoint (atomically, as every checkpoint) and raises :class:`Preempted`. Repeats of a signal
while it does so are counted and change nothing, so the checkpoint in progress completes. The
handlers that were installed before (submitit's, which requeues the job) are put back and named on
the exception, for the command to hand the signal on to them (:func:`hand_on`).
"""

from __future__ import annotations

import os
import signal
import threading
import time

STOP_SIGNALS = (signal.SIGTERM, signal.SIGUSR1, signal.SIGUSR2)


class Preempted(BaseException):  # noqa: N818 (like KeyboardInterrupt: a request, not an error)
    """A run stopped by a stop signal after writing its checkpoint."""

    def __init__(self, signum: int, step: int, checkpoint, received_at: float, previous, repeats: int = 0):
        self.signum, self.step, self.checkpoint = signum, step, checkpoint
        self.received_at, self.previous, self.repeats = received_at, previous, repeats
        super().__init__(f"{signal.Signals(signum).name} at step {step}; checkpoint {checkpoint}")

    @property
    def name(self) -> str:
        return signal.Signals(self.signum).name


class StopSignals:
    """``with StopSignals() as stop``: :data:`STOP_SIGNALS` noted in ``stop.signum`` for the block
    (main thread only: elsewhere Python cannot install handlers and nothing changes)."""

    def __init__(self):
        self.signum: int | None = None
        self.received_at: float | None = None
        self.repeats = 0
        self.previous: dict[int, object] = {}

    def _note(self, signum, frame) -> None:
        if self.signum is None:
            self.signum, self.received_at = signum, time.monotonic()
        else:
            self.repeats += 1

    def __enter__(self) -> StopSignals:
        if threading.current_thread() is threading.main_thread():
            for signum in STOP_SIGNALS:
                self.previous[signum] = signal.signal(signum, signal.SIG_IGN)
            _start_helpers_ignoring_them()
            for signum in STOP_SIGNALS:
                signal.signal(signum, self._note)
        return self

    def __exit__(self, *exc) -> None:
        for signum, handler in self.previous.items():
            signal.signal(signum, handler)

    def preempted(self, step: int, checkpoint) -> Preempted:
        return Preempted(
            self.signum, step, checkpoint, self.received_at, self.previous.get(self.signum), self.repeats
        )


def _start_helpers_ignoring_them() -> None:
    """multiprocessing's resource tracker, started now, inherits the ignored stop signals: a
    scheduler signals every process of the job, and a tracker killed by SIGUSR1 is relaunched with
    a screen of KeyErrors for the shared memory it no longer knows (it ignores SIGTERM itself)."""
    from multiprocessing import resource_tracker

    resource_tracker.ensure_running()


def hand_on(stop: Preempted) -> None:
    """The signal to the handler that was there before the run (submitit's requeues the job and
    exits); where there was none, the exit status of a process the signal ended (128 + number)."""
    if callable(stop.previous):
        stop.previous(stop.signum, None)
    raise SystemExit(128 + stop.signum)


def in_scheduled_job() -> bool:
    """True inside a submitit job or a SLURM job started again (``SLURM_RESTART_COUNT`` >= 1)."""
    return bool(os.environ.get("SUBMITIT_EXECUTOR")) or int(os.environ.get("SLURM_RESTART_COUNT") or 0) > 0
