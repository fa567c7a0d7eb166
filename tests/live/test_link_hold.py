"""link_held: the loop thread is busy (a fit, a controller design, a session build) and a
helper thread keeps the board's watchdog fed with zero-torque, actuators-hold COMMANDs."""

from __future__ import annotations

import itertools
import threading
import time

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
