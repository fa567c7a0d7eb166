"""SerialRigDriver's own duties: opening, refusing, sanitising, clamping, surviving a lost port."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest

from drivers import driver_names, open_driver
from drivers.base import RigCommand
from drivers.serial import BoardEmulator, SerialLinkError, SerialRigDriver
from drivers.serial.board import STROKE_M
from drivers.serial.protocol import Command, State, decode_frame, encode_state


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
        now = time.monotonic()
        s = d.read(now)
        # t_s is the sample's own time on the caller's clock (settle's): within a tick or two.
        assert abs(s.t_s - now) < 0.005 and s.fault == "" and len(s.actuator_positions_m) == 2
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
        off = decode_frame(written[0].strip(b"\x00"))
        assert isinstance(off, Command)
        assert (off.enable, off.torque_left_nm, off.torque_right_nm) == (0, 0.0, 0.0)
        d._port = real
    finally:
        d.close()


class _ScriptedPort:
    """Stands in for the port once the handshake is done: returns the bytes queued."""

    def __init__(self) -> None:
        self.queued = b""

    def read(self, n: int) -> bytes:
        out, self.queued = self.queued[:n], self.queued[n:]
        return out

    def write(self, data: bytes) -> int:
        return len(data)

    def flush(self) -> None:
        pass

    def close(self) -> None:
        pass


def test_sample_times_follow_the_board_clock_to_the_microsecond(emu: BoardEmulator) -> None:
    """Each tick reads one STATE taken 0.3 ms before it, but every 10th one 0.4 ms later
    (the board's own 1 kHz STATE when a COMMAND came late). The reported sample times are
    the board's, shifted by one slowly moving phase: consecutive ones differ by the board's
    own interval to within 2 µs, whenever the frames happen to be read; a tick with no new
    STATE reports the same sample, a tick older; a jump of the caller's clock re-phases."""
    d = SerialRigDriver(emu.path)
    emu.stop()
    port = _ScriptedPort()
    d._port = port
    seq0 = (d._tracker.last or 0) + 1  # numbering goes on from the handshake's STATEs
    board0_us = 3_600_000_000
    ticks = 2000
    times: list[float] = []
    boards: list[float] = []
    for k in range(ticks):
        late_us = 400 if k % 10 == 0 else 0
        board_us = board0_us + 1000 * k - 300 + late_us
        port.queued += encode_state(
            State(seq0 + k, 0, board_us, 0, 0, 0.0, 0.0, 0, 0, 0, 0, (0.0, 0.0))
        )
        s = d.read(50.0 + 1e-3 * k)
        times.append(s.t_s)
        boards.append(board_us * 1e-6)
    steps = np.diff(times) - np.diff(boards)
    assert np.max(np.abs(steps)) < 2e-6
    # On average a sample is reported at its tick (the usual delay is not knowable).
    assert abs(np.mean(50.0 + 1e-3 * np.arange(ticks) - np.array(times))) < 5e-5
    stale = d.read(50.0 + 1e-3 * ticks)  # nothing new arrived
    assert stale.t_s == times[-1] and stale.seq == seq0 + ticks - 1
    port.queued += encode_state(
        State(seq0 + ticks, 0, board0_us + 1000 * ticks, 0, 0, 0.0, 0.0, 0, 0, 0, 0, (0.0, 0.0))
    )
    jumped = d.read(90.0)  # the caller's clock jumped 40 s: the phase restarts from it
    assert jumped.t_s == pytest.approx(90.0, abs=1e-9)
    d.close()


def _state(seq: int, board_us: int, counts: int) -> bytes:
    return encode_state(State(seq, 0, board_us, counts, counts, 0.0, 0.0, 0, 0, 0, 0, (0.0, 0.0)))


def test_a_forged_state_far_ahead_does_not_break_the_link(emu: BoardEmulator) -> None:
    """One STATE with a valid CRC and a seq 2³⁰ ahead used to be adopted, and every genuine
    STATE after it was rejected as stale until restart. Now it is never adopted; a forged
    board time far ahead, or a board that starts its numbering over, costs RESYNC_RUN
    STATEs (longer than the host's 5-tick heartbeat: the session stops) and then the link
    carries on by itself."""
    from drivers.serial.protocol import RESYNC_RUN

    d = SerialRigDriver(emu.path)
    emu.stop()
    port = _ScriptedPort()
    d._port = port
    seq = (d._tracker.last or 0) + 1
    board_us = d.board_time_us + 1000
    port.queued += _state(seq + 2**30, board_us, 777)  # forged: far ahead
    for k in range(5):
        port.queued += _state(seq + k, board_us + 1000 * k, k)
        s = d.read(1.0 + 0.001 * k)
        assert (s.seq, s.encoder_left_counts) == (seq + k, k)  # every genuine one is used
    assert d.stats["far_seq"] == 1
    # A forged time far ahead with the next seq is adopted once (the CRC is good) ...
    seq, board_us = seq + 5, board_us + 5000
    port.queued += _state(seq, board_us + 3_600_000_000, 555)
    assert d.read(1.01).encoder_left_counts == 555
    # ... the genuine ones after it look older and are refused, RESYNC_RUN − 1 of them ...
    got = []
    for k in range(1, RESYNC_RUN + 2):
        port.queued += _state(seq + k, board_us + 1000 * k, k)
        got.append(d.read(1.01 + 0.001 * k).encoder_left_counts)
    assert got == [555] * (RESYNC_RUN - 1) + [RESYNC_RUN, RESYNC_RUN + 1]  # then taken again
    assert d.stats["time_resyncs"] == 1
    # A board that starts over at seq 1 with its clock at zero: resynced the same way.
    got = []
    for k in range(RESYNC_RUN + 1):
        port.queued += _state(1 + k, 1000 * (k + 1), 100 + k)
        got.append(d.read(1.1 + 0.001 * k).encoder_left_counts)
    assert got == [RESYNC_RUN + 1] * (RESYNC_RUN - 1) + [100 + RESYNC_RUN - 1, 100 + RESYNC_RUN]
    assert d.stats["seq_resyncs"] == 1
    d.close()
