"""SerialRigDriver's own duties: opening, refusing, sanitising, clamping, surviving a lost port."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Iterator

import pytest

from drivers import driver_names, open_driver
from drivers.base import RigCommand
from drivers.serial import BoardEmulator, SerialLinkError, SerialRigDriver
from drivers.serial.board import STROKE_M
from drivers.serial.protocol import Command, decode_frame


@pytest.fixture
def emu() -> Iterator[BoardEmulator]:
    before = set(threading.enumerate())
    with BoardEmulator(seed=5, watchdog_s=0.5) as e:
        yield e
    assert set(threading.enumerate()) <= before


def settle(d: SerialRigDriver, cmd: RigCommand, ticks: int = 10) -> None:
    for _ in range(ticks):
        d.write(cmd)
        time.sleep(0.001)
        d.read(time.monotonic())


def test_registered_and_url_required() -> None:
    assert "serial" in driver_names()
    with pytest.raises(ValueError, match="url"):
        open_driver("serial")


def test_unopenable_port_is_one_clear_error() -> None:
    with pytest.raises(SerialLinkError, match="cannot open"):
        SerialRigDriver("/dev/no-such-port")


def test_no_board_is_a_bounded_clear_error() -> None:
    start = time.monotonic()
    # loop:// echoes our own HELLO back: a host frame, never mistaken for an answer.
    with pytest.raises(SerialLinkError, match=r"HELLO_ACK did not arrive within 0\.1 s"):
        SerialRigDriver("loop://", hello_timeout_s=0.1)
    assert time.monotonic() - start < 0.3


def test_bad_configuration_is_refused() -> None:
    with pytest.raises(ValueError, match="actuator_count"):
        SerialRigDriver("loop://", actuator_count=4)
    with pytest.raises(ValueError, match="link_timeout_s"):
        SerialRigDriver("loop://", link_timeout_s=math.nan)


def test_commands_are_clamped_to_the_configured_limits(emu: BoardEmulator) -> None:
    d = SerialRigDriver(emu.path, torque_limit_nm=5.0)
    try:
        settle(d, RigCommand(100.0, -100.0, (0.5, -0.2)))
        assert emu.board.commanded_torque_nm == (5.0, -5.0)
        assert emu.board.setpoints_m == pytest.approx((STROKE_M, 0.0))
        assert d.stats["clamped_commands"] == 10 and d.rejected_commands == 0
    finally:
        d.close()


def test_bad_set_points_hold_the_actuators_and_are_counted(emu: BoardEmulator) -> None:
    d = SerialRigDriver(emu.path)
    try:
        settle(d, RigCommand(0.0, 0.0, (0.1, 0.1)), 3)
        held = emu.board.positions_m
        settle(d, RigCommand(0.0, 0.0, (0.1, math.nan)), 1)
        settle(d, RigCommand(0.0, 0.0, (0.1, 0.1, 0.1)), 1)  # 3 set-points for 2 actuators
        assert d.rejected_commands == 2
        assert emu.board.setpoints_m == pytest.approx(tuple(held), abs=1e-3)
    finally:
        d.close()


def test_sensors_come_from_the_newest_state(emu: BoardEmulator) -> None:
    d = SerialRigDriver(emu.path)
    try:
        settle(d, RigCommand(2.0, 2.0, (0.076, 0.076)), 20)
        s = d.read(12.5)
        # t_s is the sample's own time on the caller's clock: at most a little before 12.5 s.
        assert 12.4 < s.t_s <= 12.5 and s.fault == "" and len(s.actuator_positions_m) == 2
        assert s.seq > 10 and d.command_seq - d.echo_seq in (0, 1)  # the board keeps up
        assert d.board_id == emu.board.board_id
        assert set(d.stats) >= {"frames_ok", "crc_errors", "dropped_seq", "stale"}
    finally:
        d.close()


def test_safe_stop_and_close_never_raise_when_the_port_is_gone(emu: BoardEmulator) -> None:
    d = SerialRigDriver(emu.path)
    settle(d, RigCommand(1.0, 1.0), 3)
    d._port.close()  # the USB cable is pulled
    d.safe_stop()
    d.write(RigCommand(1.0, 1.0))
    assert d.read(0.0).fault in ("port_error", "link_lost")
    d.close()
    d.close()
    d.safe_stop()


def test_safe_stop_still_sends_motors_off_after_a_read_error(emu: BoardEmulator) -> None:
    d = SerialRigDriver(emu.path)
    try:
        settle(d, RigCommand(1.0, 1.0), 3)
        real = d._port
        written: list[bytes] = []

        class ReadBroken:
            """The port's read side fails (a flaky adapter); its write side still works."""

            in_waiting = 1

            def read(self, *_a: object) -> bytes:
                raise OSError("read failed")

            def write(self, frame: bytes) -> int:
                written.append(bytes(frame))
                return int(real.write(frame))

            def __getattr__(self, name: str) -> object:
                return getattr(real, name)

        d._port = ReadBroken()
        assert d.read(0.0).fault == "port_error"
        d.write(RigCommand(1.0, 1.0))
        assert written == [], "ordinary commands stop after a port error"
        d.safe_stop()
        assert len(written) == 1, "the motors-off frame must still be tried"
        off = decode_frame(written[0].rstrip(b"\x00"))
        assert isinstance(off, Command)
        assert (off.enable, off.torque_left_nm, off.torque_right_nm) == (0, 0.0, 0.0)
        d._port = real
    finally:
        d.close()
