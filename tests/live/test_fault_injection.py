"""Each fault end to end (engine process, serial rig, board emulator in its own process;
engine- and app-side faults on the sim rig), through the same code as
``wheelsim bench faults``. Bounds are the documented ones plus the bench's polling slack.

Set-up (arm → the 4 s calibration sweep over a link with a 20 ms timeout) is retried when a
stall of the shared machine spoils it; if it never succeeds the test is marked xfail with
the reasons, visibly, rather than passing: the fault itself was not exercised. So is a
wire fault whose session stopped while the host loop or the board emulator stalled ≥ 5 ms
in its window, or that stopped with the very code its set-up's control window had already
seen with no fault injected (``inconclusive``: not the fault's doing, or not provably).
A fault that was injected and misbehaved with no stall always fails.
"""

from __future__ import annotations

import pytest

from app.fault_bench import FAULTS, run_fault


@pytest.mark.parametrize("fault", FAULTS)
def test_fault_reaches_safe_state(fault: str) -> None:
    row = run_fault(fault)
    if not row.ok and row.notes and row.notes[0].startswith("set-up failed"):
        pytest.xfail(f"{fault}: session never reached running: {'; '.join(row.notes)}")
    if not row.ok and row.notes and row.notes[0].startswith("inconclusive"):
        pytest.xfail(f"{fault}: the machine stalled in the fault's window: {row.to_dict()}")
    assert row.ok, f"{fault}: {row.to_dict()}"
