"""link_held: the loop thread is busy (a fit, a controller design, a session build) and a
helper thread keeps the board's watchdog fed with zero-torque, actuators-hold COMMANDs."""

from __future__ import annotations

import itertools
import threading
import time
from multiprocessing.connection import Connection

import pytest

from drivers.base import RigCommand
from engine.live.link_hold import HOLD_PERIOD_S, link_held

BOARD_WATCHDOG_S = 0.05


class _Recorder:
    def __init__(self) -> None:
        self.writes: list[tuple[float, RigCommand, str]] = []

    def write(self, command: RigCommand) -> None:
        self.writes.append((time.monotonic(), command, threading.current_thread().name))


def test_a_busy_loop_thread_still_feeds_the_watchdog_with_zero_torque() -> None:
    rig = _Recorder()
    start = time.monotonic()
    with link_held(rig) as sent:  # type: ignore[arg-type]
        time.sleep(0.2)  # the loop thread's 200 ms of fitting: no COMMAND of its own
    end = time.monotonic()
    after = len(rig.writes)
    time.sleep(3 * HOLD_PERIOD_S)
    assert len(rig.writes) == after == sent[0]  # the helper stopped with the block
    stamps = [start] + [t for t, _, _ in rig.writes] + [end]
    assert max(b - a for a, b in itertools.pairwise(stamps)) < BOARD_WATCHDOG_S
    assert after >= 0.2 / HOLD_PERIOD_S / 2  # ~20 at 10 ms; half allows a slow machine
    assert {c for _, c, _ in rig.writes} == {RigCommand(0.0, 0.0)}  # zero torque, hold
    assert {n for _, _, n in rig.writes} == {"wheelsim-link-hold"}


def test_the_helper_stops_when_the_block_raises() -> None:
    rig = _Recorder()
    with pytest.raises(RuntimeError, match="fit failed"), link_held(rig):  # type: ignore[arg-type]
        raise RuntimeError("fit failed")
    n = len(rig.writes)
    time.sleep(3 * HOLD_PERIOD_S)
    assert len(rig.writes) == n >= 1  # the first one goes out at once


def test_a_period_that_is_not_positive_is_refused() -> None:
    with pytest.raises(ValueError, match="period_s"), link_held(_Recorder(), 0.0):  # type: ignore[arg-type]
        pass


def _busy_at_fifo(conn: Connection) -> None:
    """Child: pinned to one core at SCHED_FIFO, computes 200 ms in pure Python inside
    link_held, and reports the gaps between the helper's commands."""
    import os

    try:
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
    except OSError as exc:
        conn.send(("skip", str(exc)))
        return
    rig = _Recorder()
    start = time.monotonic()
    with link_held(rig):  # type: ignore[arg-type]
        x = 0
        while time.monotonic() - start < 0.2:  # never blocks: the loop thread's fit
            x += 1
    end = time.monotonic()
    stamps = [start] + [t for t, _, _ in rig.writes] + [end]
    conn.send(("ok", [b - a for a, b in itertools.pairwise(stamps)]))


def test_at_sched_fifo_on_one_core_the_helper_preempts_a_busy_loop_thread() -> None:
    """The engine's case: both threads on one core at SCHED_FIFO, the loop thread never
    blocking. At equal priority the helper sent one COMMAND per block; one level above
    it preempts, and the gaps stay well inside the board's 50 ms watchdog."""
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    parent, child = ctx.Pipe()
    proc = ctx.Process(target=_busy_at_fifo, args=(child,))
    proc.start()
    try:
        assert parent.poll(20.0), "the child did not report"
        kind, value = parent.recv()
    finally:
        proc.join(5.0)
    if kind == "skip":
        pytest.skip(f"SCHED_FIFO not permitted here: {value}")
    assert len(value) >= 6  # ~10 commands in 200 ms at 10 ms + the lock's switch interval
    assert max(value) < BOARD_WATCHDOG_S * 0.6
