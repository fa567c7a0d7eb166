"""The driver contract: what every rig backend must do, whatever is behind it.

Each check takes a :class:`ContractBackend`, which opens the driver under test and gives
the check a clock and a tick (virtual for ``sim``, real time for ``serial`` against the board
emulator), the hardware e-stop input and the true drive torque. Deadlines are counted in
ticks (loop periods), as the loop experiences them. ``test_contract.py`` runs every check
in :data:`CHECKS` on every backend.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from typing import Protocol

from drivers.base import RigCommand, RigDriver, RigSensors

ZERO_TOL_NM = 0.1
"""'Zero torque' within the sim's torque ripple (σ = 0.2 % of 8 N·m = 0.016 N·m) [N·m]."""


class ContractBackend(Protocol):
    tick_s: float

    def open(self) -> RigDriver: ...
    def now_s(self) -> float: ...
    def wait_tick(self) -> None: ...
    def set_estop(self, pressed: bool) -> None: ...
    def true_motor_torque_nm(self) -> tuple[float, float]: ...


def _tick(b: ContractBackend, d: RigDriver, cmd: RigCommand | None) -> RigSensors:
    if cmd is not None:
        d.write(cmd)
    b.wait_tick()
    return d.read(b.now_s())


def _finite(s: RigSensors) -> bool:
    values = (s.t_s, s.motor_left_torque_nm, s.motor_right_torque_nm, *s.actuator_positions_m)
    return all(math.isfinite(v) for v in values)


def check_read_is_finite_and_seq_increases(b: ContractBackend) -> None:
    d = b.open()
    try:
        assert isinstance(d, RigDriver) and d.name
        seqs = []
        for _ in range(40):
            s = _tick(b, d, RigCommand(0.5, -0.5))
            assert isinstance(s, RigSensors) and _finite(s), s
            assert isinstance(s.encoder_left_counts, int) and s.fault == "", s
            seqs.append(s.seq)
        assert all(b2 >= a for a, b2 in itertools.pairwise(seqs)), seqs
        assert seqs[-1] - seqs[0] >= 20, seqs  # one new sample per tick, give or take
    finally:
        d.close()


def check_torque_is_reflected_within_a_few_ms(b: ContractBackend) -> None:
    d = b.open()
    try:
        for _ in range(10):  # the sim's 2 ms lag reaches 90 % in 4.6 ms
            s = _tick(b, d, RigCommand(2.0, -1.0))
            if s.motor_left_torque_nm > 1.8 and s.motor_right_torque_nm < -0.9:
                break
        else:
            raise AssertionError(f"torque not reflected within 10 ticks: {s}")
    finally:
        d.close()


def check_non_finite_command_is_rejected_and_counted(b: ContractBackend) -> None:
    d = b.open()
    try:
        before = getattr(d, "rejected_commands")  # noqa: B009 - part of the contract
        for bad in (math.nan, math.inf, -math.inf):
            s = _tick(b, d, RigCommand(bad, 1.0))
            assert _finite(s), s
        assert getattr(d, "rejected_commands") == before + 3  # noqa: B009
        for _ in range(10):
            s = _tick(b, d, RigCommand(math.nan, 1.0))
        assert abs(s.motor_left_torque_nm) < ZERO_TOL_NM, s  # the bad side went to zero
        assert s.motor_right_torque_nm > 0.8, s  # the good side still applied
    finally:
        d.close()


def check_safe_stop_zeroes_torque_within_two_ticks(b: ContractBackend) -> None:
    d = b.open()
    try:
        for _ in range(15):
            s = _tick(b, d, RigCommand(3.0, 3.0))
        assert s.motor_left_torque_nm > 2.5, s
        d.safe_stop()
        d.safe_stop()  # idempotent
        for _ in range(2):
            s = _tick(b, d, None)
        assert abs(s.motor_left_torque_nm) < ZERO_TOL_NM, s
        assert abs(s.motor_right_torque_nm) < ZERO_TOL_NM, s
    finally:
        d.close()


def check_estop_input_is_visible(b: ContractBackend) -> None:
    d = b.open()
    try:
        assert not _tick(b, d, RigCommand(1.0, 1.0)).estop_pressed
        b.set_estop(True)
        seen = any(_tick(b, d, RigCommand(1.0, 1.0)).estop_pressed for _ in range(5))
        assert seen, "e-stop input not visible within 5 ticks"
        b.set_estop(False)
        for _ in range(5):
            s = _tick(b, d, RigCommand(1.0, 1.0))
        assert not s.estop_pressed
    finally:
        d.close()


def check_close_leaves_the_motors_at_zero(b: ContractBackend) -> None:
    d = b.open()
    for _ in range(15):
        _tick(b, d, RigCommand(3.0, -3.0))
    assert abs(b.true_motor_torque_nm()[0]) > 2.5
    d.close()
    d.close()  # idempotent
    for _ in range(3):
        b.wait_tick()
    left, right = b.true_motor_torque_nm()
    assert abs(left) < ZERO_TOL_NM and abs(right) < ZERO_TOL_NM, (left, right)


CHECKS: dict[str, Callable[[ContractBackend], None]] = {
    name.removeprefix("check_"): fn for name, fn in globals().items() if name.startswith("check_")
}
