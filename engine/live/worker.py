"""Work too slow for a tick, done beside the loop: fits, controller design, session builds.

The loop thread submits a job and goes on ticking (holding the rig with its normal,
supervised commands); each tick it polls :meth:`OffTickWorker.poll` and, once the job has
finished, swaps its result in at that tick boundary. Nothing here touches the driver: only
the loop thread writes to the rig.

The worker is one thread of the engine process, so it shares the interpreter lock with the
loop. Three things keep it from delaying ticks:

- it runs on the cores the loop does not own;
- the engine's switch interval (:data:`SWITCH_INTERVAL_S`) bounds how long the loop waits
  for the lock when it wakes while the worker holds it;
- it runs at SCHED_FIFO :data:`WORKER_PRIORITY`, the lowest real-time priority: below the
  loop, the board emulator and the heartbeat agent, above every ordinary process. Under
  SCHED_OTHER a busy machine preempted it *while it held the lock*, and the loop, woken on
  time, waited for a thread that was not running: 3 and 4 overruns in a row in the design
  phase with one core kept busy (stress-ng --cpu 1), one short of `deadline_overrun`.
  (Inheriting the loop's own priority, as a thread created by it would, would outrank the
  emulator and the agent on their core.) Where real-time scheduling is refused it runs as
  an ordinary thread.

numpy's and SciPy's linear algebra release the lock while they compute.
"""

from __future__ import annotations

import contextlib
import os
import queue
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Generic, TypeVar

T = TypeVar("T")

WORKER_PRIORITY = 1
"""SCHED_FIFO priority of the worker thread (see the module's docstring)."""
SWITCH_INTERVAL_S = 0.0002
"""The engine process's interpreter-lock switch interval while a job runs: the loop, woken
at its deadline, waits at most about this long for the lock (Python's default, 5 ms, is
five ticks)."""


@dataclass(frozen=True)
class JobResult(Generic[T]):
    """A finished job: its value, or the error it raised (as one line)."""

    job_id: int
    value: T | None
    error: str
    wall_s: float


class OffTickWorker:
    """One background thread running one job at a time, for the loop thread."""

    def __init__(self, loop_cpu: int | None = None) -> None:
        self._jobs: queue.SimpleQueue[tuple[int, Callable[[], object]] | None] = queue.SimpleQueue()
        self._done: queue.SimpleQueue[JobResult[object]] = queue.SimpleQueue()
        self._loop_cpu = loop_cpu
        self._next_id = 0
        self.pending: int | None = None
        """The id of the job in progress (None: idle)."""
        self._saved_interval = sys.getswitchinterval()
        self._thread = threading.Thread(target=self._run, name="engine-off-tick", daemon=True)
        self._thread.start()

    def submit(self, job: Callable[[], object]) -> int:
        """Queue ``job``; returns its id. One at a time: a second submit while one is
        pending is refused with ``RuntimeError`` (the loop asks only when idle)."""
        if self.pending is not None:
            raise RuntimeError("a job is already running")
        self._next_id += 1
        self.pending = self._next_id
        sys.setswitchinterval(SWITCH_INTERVAL_S)
        self._jobs.put((self._next_id, job))
        return self._next_id

    def poll(self) -> JobResult[object] | None:
        """The pending job's result once it has finished, else None (real-time safe: a
        non-blocking queue read; results of abandoned jobs are dropped here)."""
        while True:
            try:
                result = self._done.get_nowait()
            except queue.Empty:
                return None
            if result.job_id == self.pending:
                self.pending = None
                sys.setswitchinterval(self._saved_interval)
                return result

    def abandon(self) -> None:
        """Forget the job in progress (its result will be dropped when it comes)."""
        if self.pending is not None:
            self.pending = None
            sys.setswitchinterval(self._saved_interval)

    def close(self) -> None:
        self._jobs.put(None)
        self._thread.join(5.0)

    def _run(self) -> None:
        self._schedule()
        while True:
            item = self._jobs.get()
            if item is None:
                return
            job_id, job = item
            t0 = time.perf_counter()
            try:
                value = job()
                error = ""
            except Exception as exc:  # reported to the loop, which latches a fault
                value = None
                error = str(exc) or exc.__class__.__name__
            self._done.put(JobResult(job_id, value, error, time.perf_counter() - t0))

    def _schedule(self) -> None:
        tid = threading.get_native_id()
        try:
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(WORKER_PRIORITY))
        except (OSError, AttributeError):
            with contextlib.suppress(OSError, AttributeError):
                os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
        others = set(range(os.cpu_count() or 1)) - {self._loop_cpu}
        if self._loop_cpu is not None and others:
            with contextlib.suppress(OSError):
                os.sched_setaffinity(tid, others)
