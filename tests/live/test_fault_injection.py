"""Each fault end to end (engine process, serial rig, board emulator in its own process;
engine- and app-side faults on the sim rig), through the same code as
``wheelsim bench faults``. Bounds are the documented ones plus the bench's polling slack.

Every fault must be judged and pass. ``run_fault`` retries in a fresh session while a row
cannot be judged — its set-up (arm → the 4 s calibration sweep → 5 s of clean running)
failed, or a wire fault's session stopped while the host loop or the board emulator
stalled ≥ 5 ms in its window, or stopped with a code its set-up saw with no fault
injected — up to ``ATTEMPTS`` times; a row still unjudged then fails here, with its
reasons, like a fault that misbehaved. (Until 2026-12-21 such rows were xfail; the serial
session then faulted by itself, and that xfail hid it.)
"""

from __future__ import annotations

import pytest

from app.fault_bench import FAULTS, run_fault


@pytest.mark.parametrize("fault", FAULTS)
def test_fault_reaches_safe_state(fault: str) -> None:
    row = run_fault(fault)
    assert row.ok, f"{fault}: {row.to_dict()}"
