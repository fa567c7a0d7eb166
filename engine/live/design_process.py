"""The session design's slow part in a process of its own: no interpreter lock shared with
the loop.

Fitting the calibration sweep and designing the observer and the speed controllers
(python-control, SciPy) took 10–15 ms, and in a thread of the engine process it held the
interpreter lock for up to 2.5–3.8 ms at a stretch even when warm (a 0.5 ms probe thread
beside it, switch interval 0.2 ms): the loop, woken on time, waited for the lock and
overran 3–8 ticks in a row in the design phase, latching `deadline_overrun` in about one
serial set-up in three. A process has its own lock. It is started before the loop enters
real time (an ordinary process, off the loop's core), gets plain data (the parameters and
the sweep), and answers plain data (:class:`DesignResult`); the loop's worker thread waits
for the answer (a pipe read: the lock released) and builds the renderer from the gains,
which is quick.
"""

from __future__ import annotations

import contextlib
import os
import socket
import subprocess
import sys
import threading
from dataclasses import dataclass
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

from engine.calibration import CalibrationResult, SweepData, fit_sweep
from engine.control_design import RendererDesign, design_renderer
from engine.params import SimParams

ANSWER_TIMEOUT_S = 30.0
"""A design that takes longer than this is a failure (it takes ~15 ms)."""


@dataclass(frozen=True)
class DesignResult:
    calibration: CalibrationResult
    renderer: RendererDesign


def design(params: SimParams, data: SweepData) -> DesignResult:
    """Fit the sweep and design the renderer's gains on it (runs in the design process)."""
    cal = fit_sweep(data, params.rig)
    left, right = cal.rim_models()
    return DesignResult(cal, design_renderer(params, left, right))


def _serve(conn: Connection, loop_cpu: int | None) -> None:
    others = set(range(os.cpu_count() or 1)) - {loop_cpu}
    if loop_cpu is not None and others:
        with contextlib.suppress(OSError):
            os.sched_setaffinity(0, others)
    while True:
        try:
            job = conn.recv()
        except (EOFError, OSError):
            return
        if job is None:
            return
        params, data = job
        try:
            conn.send((design(params, data), ""))
        except Exception as exc:  # reported to the loop, which latches calibration_failed
            conn.send((None, str(exc) or exc.__class__.__name__))


class DesignProcess:
    """The design process, for the loop's worker thread (one request at a time).

    A plain subprocess on one end of a socket pair (the engine process is a daemonic
    multiprocessing child, which may not start children of its own); it ends when its
    end of the pair closes, so it never outlives the engine."""

    def __init__(self, loop_cpu: int | None = None) -> None:
        mine, theirs = socket.socketpair()
        root = str(Path(__file__).resolve().parents[2])
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH")) if p)
        cpu = "" if loop_cpu is None else str(loop_cpu)
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "engine.live.design_process", str(theirs.fileno()), cpu],
            pass_fds=(theirs.fileno(),),
            env=env,
            stdin=subprocess.DEVNULL,
        )
        theirs.close()
        self._conn = Connection(mine.detach())
        self._lock = threading.Lock()

    def request(self, params: SimParams, data: SweepData) -> DesignResult:
        """Send one job and wait for its answer (blocking: call it off the loop thread)."""
        with self._lock:
            self._conn.send((params, data))
            if not self._conn.poll(ANSWER_TIMEOUT_S):
                raise RuntimeError(f"the design process did not answer in {ANSWER_TIMEOUT_S:g} s")
            answer: Any = self._conn.recv()
        result, error = answer
        if error:
            raise RuntimeError(error)
        assert isinstance(result, DesignResult)
        return result

    def close(self) -> None:
        with contextlib.suppress(OSError, ValueError):
            self._conn.send(None)
        with contextlib.suppress(OSError):
            self._conn.close()
        try:
            self._proc.wait(5.0)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait(5.0)


if __name__ == "__main__":
    # Through the module's own name, so what it pickles names engine.live.design_process
    # (run with -m, this file's classes would be __main__'s).
    from engine.live import design_process

    design_process._serve(Connection(int(sys.argv[1])), int(sys.argv[2]) if sys.argv[2] else None)
