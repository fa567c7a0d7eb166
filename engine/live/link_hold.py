"""Keep a rig's link alive while the loop thread is busy with something other than ticks.

A serial I/O board trips its watchdog after 50 ms without a COMMAND (docs/serial-protocol.md),
as it must. Between the calibration sweep and the first tick of the session the loop
thread fits the sweep and designs the session's controllers; while idle it may build a
newly loaded session. Neither sends a COMMAND: here the design and the platform's set-up alone took 26 ms after
the fit, and in about one arm in three the whole gap reached the watchdog: the board
tripped and the session faulted ``driver_fault: board_watchdog`` before it began. :func:`link_held` sends zero-torque, actuators-hold COMMANDs from a helper
thread every :data:`HOLD_PERIOD_S` meanwhile — what the loop itself would send then — and
stops it before the block ends, so the loop thread owns the driver again.

The driver is not thread-safe; inside the block only the helper touches it.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager

from drivers.base import RigCommand, RigDriver

HOLD_PERIOD_S = 0.01
"""One COMMAND per 10 ms: a fifth of the board's watchdog, so a helper thread that waits
up to 5 ms for the interpreter lock (its switch interval) still holds the link."""

_HOLD = RigCommand(0.0, 0.0)  # zero torque; no set-points: the actuators hold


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
