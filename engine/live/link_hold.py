"""Keep a rig's link alive while the loop thread is busy with something other than ticks.

A serial I/O board trips its watchdog after 50 ms without a COMMAND (docs/serial-protocol.md),
as it must. Between the calibration sweep and the first tick of the session the loop
thread fits the sweep and designs the session's controllers; while idle it may build a
newly loaded session. Neither sends a COMMAND: here the design and the platform's set-up
alone took 26 ms after the fit, and in about one arm in three the whole gap reached the
watchdog: the board tripped and the session faulted ``driver_fault: board_watchdog``
before it began. :func:`link_held` sends zero-torque, actuators-hold COMMANDs from a
helper thread every :data:`HOLD_PERIOD_S` meanwhile — what the loop itself would send
then — and stops it before the block ends, so the loop thread owns the driver again.

The driver is not thread-safe; inside the block only the helper touches it.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Iterator
from contextlib import contextmanager

from drivers.base import RigCommand, RigDriver

HOLD_PERIOD_S = 0.01
"""One COMMAND per 10 ms: a fifth of the board's watchdog, so a helper thread that waits
up to 5 ms for the interpreter lock (its switch interval) still holds the link."""

_HOLD = RigCommand(0.0, 0.0)  # zero torque; no set-points: the actuators hold


def _outrank_the_loop_thread() -> None:
    """Run this (helper) thread one real-time priority above the loop thread.

    The engine's threads share one core at SCHED_FIFO, where a thread at the same priority
    runs only when the running one blocks: the loop thread computing the fit never does,
    so at equal priority the helper sent its first COMMAND and no other until the block
    ended (a 27 ms fit, a 25 ms design: one COMMAND each, measured). One level above, it
    preempts the loop thread whenever its 10 ms are up, then waits at most the
    interpreter's switch interval (5 ms) for the lock: COMMANDs came 18–20 ms apart in
    the same blocks. At normal scheduling the kernel time-slices the two threads."""
    try:
        if os.sched_getscheduler(0) != os.SCHED_FIFO:
            return
        priority = os.sched_getparam(0).sched_priority
        top = os.sched_get_priority_max(os.SCHED_FIFO)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(min(priority + 1, top)))
    except (OSError, AttributeError):  # not permitted, or not Linux: time-sliced anyway
        return


@contextmanager
def link_held(driver: RigDriver, period_s: float = HOLD_PERIOD_S) -> Iterator[list[int]]:
    """Within the block a helper thread writes a zero-torque command every ``period_s``.

    Yields a one-item list that counts the commands the helper sent (for tests and the
    session's record). The first is sent at once: the block may start just short of the
    board's watchdog."""
    if not period_s > 0.0:
        raise ValueError(f"period_s must be positive, got {period_s!r}")
    stop = threading.Event()
    sent = [0]

    def hold() -> None:
        _outrank_the_loop_thread()
        while True:
            driver.write(_HOLD)
            sent[0] += 1
            if stop.wait(period_s):
                return

    helper = threading.Thread(target=hold, name="wheelsim-link-hold", daemon=True)
    helper.start()
    try:
        yield sent
    finally:
        stop.set()
        helper.join()
