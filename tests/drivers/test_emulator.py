"""The board emulator end to end, and the board's firmware logic on a hand-stepped clock.

Real-time tests run the emulator in a thread on a pty with the real ``SerialRigDriver``;
they assert the documented deadlines (board watchdog 50 ms, host link timeout 20 ms) with
scheduling slack, and that wire faults are counted and never acted on.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Iterator

import pytest

from drivers.base import RigCommand, RigSensors
from drivers.serial import BoardEmulator, SerialLinkError, SerialProtocolError, SerialRigDriver
from drivers.serial.board import (
    REARM_COMMANDS,
    SPEED_LIMIT_MPS,
    STROKE_M,
    UPPER_SWITCH_M,
    BoardModel,
)
from drivers.serial.emulator import ENCODER_JUMP_COUNTS, LISTEN_TCP
from drivers.serial.protocol import (
    EN_ACTUATORS,
    EN_MOTORS,
    ST_MOTORS_ON,
    Command,
    Hello,
)

ONE_NM = RigCommand(1.0, 1.0)


@pytest.fixture(autouse=True)
def no_threads_left_behind() -> Iterator[None]:
    before = set(threading.enumerate())
    yield
    assert set(threading.enumerate()) <= before, "a test left a thread running"


@pytest.fixture
def emu() -> Iterator[BoardEmulator]:
    with BoardEmulator(seed=3) as e:
        yield e


def run(
    d: SerialRigDriver,
    seconds: float,
    cmd: RigCommand | None = ONE_NM,
    steps_s: list[float] | None = None,
) -> list[RigSensors]:
    """A 1 kHz-ish host loop for ``seconds``; ``cmd=None`` keeps the host silent.
    ``steps_s`` receives the time between successive reads (a VM freeze shows as a long one)."""
    out = []
    end = time.monotonic() + seconds
    last = time.monotonic()
    while time.monotonic() < end:
        if cmd is not None:
            d.write(cmd)
        time.sleep(0.001)
        now = time.monotonic()
        if steps_s is not None:
            steps_s.append(now - last)
        last = now
        out.append(d.read(now))
    return out


def wait_for(pred: Callable[[], bool], timeout_s: float = 0.5) -> float:
    start = time.monotonic()
    while not pred():
        assert time.monotonic() - start < timeout_s, "condition not reached in time"
        time.sleep(0.0005)
    return time.monotonic() - start


# ----------------------------------------------------------- firmware, hand clocked
def board_in_session() -> BoardModel:
    b = BoardModel(2)
    assert b.handle(Hello(1, 1), 0.0) is not None
    return b


def cmd(seq: int, nm: float = 3.0, sp: tuple[float, ...] = ()) -> Command:
    enable = EN_MOTORS | (EN_ACTUATORS if sp else 0)
    return Command(seq, 0, enable, nm, nm, sp)


def test_watchdog_trips_after_50_ms_and_rearms_after_five_in_sequence() -> None:
    b = board_in_session()
    b.handle(cmd(2), 0.0)
    b.step(0.050)
    assert b.bridges_on and not b.watchdog_tripped  # exactly 50 ms is still in time
    b.step(0.0501)
    assert b.watchdog_tripped and b.motor_torque_nm == (0.0, 0.0)
    assert b.state(0).fault_code == 1 and not b.state(0).status & ST_MOTORS_ON
    t = 0.06
    for k in range(REARM_COMMANDS - 1):
        b.handle(cmd(3 + k), t)
        t += 0.001
        assert b.watchdog_tripped and b.echo_seq == 2  # not applied yet
    b.handle(cmd(3 + REARM_COMMANDS - 1), t)
    assert not b.watchdog_tripped and b.bridges_on and b.echo_seq == 3 + REARM_COMMANDS - 1


def test_time_the_board_did_not_run_is_not_host_silence() -> None:
    # 40 ms of it discounted (the emulator's process was not scheduled): 80 ms after the
    # command the watchdog has heard only 40 ms of silence; 10.1 ms more trips it.
    b = board_in_session()
    b.handle(cmd(2), 0.0)
    b.did_not_run(0.040)
    b.step(0.080)
    assert b.bridges_on and not b.watchdog_tripped
    b.step(0.0901)
    assert b.watchdog_tripped and b.counts["stalls_not_counted"] == 1
    # A new COMMAND starts the count afresh: an earlier stall does not stretch the next one.
    b2 = board_in_session()
    b2.handle(cmd(2), 0.0)
    b2.did_not_run(0.040)
    b2.handle(cmd(3), 0.045)
    b2.step(0.0951)
    assert b2.watchdog_tripped


def test_replayed_or_old_commands_are_never_applied() -> None:
    b = board_in_session()
    b.handle(cmd(5, 1.0), 0.0)
    b.handle(cmd(5, 7.0), 0.001)  # replay with another torque
    b.handle(cmd(4, 7.0), 0.002)  # old
    assert b.commanded_torque_nm == (1.0, 1.0) and b.counts["stale_commands"] == 2


def test_actuators_are_speed_limited_and_stop_at_the_limit_switch() -> None:
    b = board_in_session()
    start = b.positions_m[0]
    seq, t = 2, 0.0
    for _ in range(100):  # 0.1 s at 0.1 m/s: 0.01 m, far from the set-point (speed-bound)
        b.handle(cmd(seq, 0.0, (STROKE_M, 0.0)), t)
        seq, t = seq + 1, t + 0.001
        b.step(t)
    assert b.positions_m[0] - start == pytest.approx(SPEED_LIMIT_MPS * 0.1, rel=1e-9)
    for _ in range(1500):
        b.handle(cmd(seq, 0.0, (STROKE_M, 0.0)), t)
        seq, t = seq + 1, t + 0.001
        b.step(t)
    s = b.state(0)
    assert b.positions_m[0] == UPPER_SWITCH_M and s.limit_flags == 0b0110  # 0 up, 1 down
    assert s.zero_flags == 0b10


def test_command_before_hello_and_a_wrong_version_are_refused() -> None:
    b = BoardModel(2)
    assert b.handle(cmd(1), 0.0) is not None and not b.bridges_on
    assert b.handle(Hello(1, 9), 0.0) is not None and not b.session


def test_a_forged_command_far_ahead_is_ignored_and_a_restarted_host_must_rearm() -> None:
    from drivers.serial.protocol import RESYNC_RUN

    b = board_in_session()
    b.handle(cmd(500), 0.0)
    assert b.handle(cmd(500 + 2**30, nm=9.0), 0.001) is None  # not applied, not adopted
    assert b.echo_seq == 500 and b.counts["stale_commands"] == 1
    b.handle(cmd(501, nm=4.0), 0.002)  # the genuine host goes on, applied as before
    assert b.echo_seq == 501 and b.bridges_on and not b.watchdog_tripped
    # A host that starts over at 1: ignored until RESYNC_RUN in a row count on, then the
    # board treats it like a watchdog trip: bridges off until REARM_COMMANDS more.
    t = 0.003
    for k in range(RESYNC_RUN):
        b.handle(cmd(1 + k), t)
        t += 0.001
    b.step(t)
    assert b.counts["seq_resyncs"] == 1 and b.watchdog_tripped and b.echo_seq == 501
    assert b.motor_torque_nm == (0.0, 0.0) and b.state(0).fault_code == 1
    for k in range(REARM_COMMANDS):
        b.handle(cmd(1 + RESYNC_RUN + k), t)
        t += 0.001
    assert not b.watchdog_tripped and b.bridges_on and b.echo_seq == RESYNC_RUN + REARM_COMMANDS


# -------------------------------------------------------------------- end to end
def until(
    d: SerialRigDriver,
    pred: Callable[[RigSensors], bool],
    cmd: RigCommand | None = ONE_NM,
    timeout_s: float = 1.0,
) -> RigSensors:
    """Run the host loop until a reading satisfies ``pred`` (VM stalls stretch time)."""
    end = time.monotonic() + timeout_s
    while True:
        s = run(d, 0.001, cmd)[-1]
        if pred(s):
            return s
        assert time.monotonic() < end, f"not reached in {timeout_s} s: {s}"


def test_host_silence_trips_the_board_watchdog(emu: BoardEmulator) -> None:
    d = SerialRigDriver(emu.path)
    try:
        until(d, lambda s: s.motor_left_torque_nm > 2.5, RigCommand(3.0, 3.0))
        # The board's own record: it trips 50 ms after the last COMMAND it applied, never
        # earlier, and later only by its loop period plus scheduling stalls.
        wait_for(lambda: emu.board.watchdog_tripped, 0.5)
        silence_s = emu.board.tripped_at_s - emu.board.last_command_s
        assert 0.050 < silence_s < 0.1, silence_s
        assert emu.motor_torque_nm == (0.0, 0.0)
        assert until(d, lambda s: s.fault != "", None).fault == "board_watchdog"
        # Commands again: re-armed after REARM_COMMANDS in sequence, torque back.
        until(d, lambda s: s.fault == "" and s.motor_left_torque_nm > 2.5, RigCommand(3.0, 3.0))
        assert emu.board.counts["watchdog_trips"] >= 1
    finally:
        d.close()


def test_link_drop_is_reported_within_the_link_timeout(emu: BoardEmulator) -> None:
    """Detection latency = 20 ms + the host's read period; the VM this runs on stalls
    threads for 10-100 ms now and then, so take the best of three drops (and require
    every one to be no earlier than the timeout)."""
    d = SerialRigDriver(emu.path)
    try:
        latencies = []
        for _ in range(3):
            until(d, lambda s: s.fault == "")
            emu.inject_fault("link_drop", 0.1)
            while True:
                d.write(RigCommand(1.0, 1.0))
                s = d.read(time.monotonic())
                if s.fault == "link_lost":
                    break
                time.sleep(0.0005)
            latencies.append(time.monotonic() - d.last_state_s)
            # No COMMAND reached the board for 100 ms: it comes back with its watchdog
            # tripped, and the host's commands re-arm it.
            until(d, lambda s: s.fault == "board_watchdog")
            if min(latencies) < 0.040:
                break
        assert all(x >= 0.020 for x in latencies) and min(latencies) < 0.040, latencies
        assert d.stats["link_lost_events"] >= len(latencies)
    finally:
        d.close()


@pytest.mark.parametrize("fault", ["corrupt", "truncate", "replay"])
def test_wire_faults_are_counted_and_never_acted_on(emu: BoardEmulator, fault: str) -> None:
    # A long link timeout: this is about bad frames, not about the VM's scheduling stalls.
    d = SerialRigDriver(emu.path, link_timeout_s=0.5)
    try:
        run(d, 0.01)
        emu.inject_fault(fault)
        steps: list[float] = []
        readings = run(d, 0.3, RigCommand(2.0, -2.0), steps)
        stats = d.stats
        if fault == "replay":
            assert stats["stale"] + stats["duplicates"] > 10, stats
        else:
            assert stats["crc_errors"] + stats["malformed"] > 10, stats
        assert emu.counts[{"corrupt": "corrupted", "truncate": "truncated"}.get(fault, "replayed")]
        seqs = [r.seq for r in readings]
        assert seqs == sorted(seqs)  # a replayed STATE never wins
        # Bad frames never fault the link. A whole-VM freeze can: over 50 ms the board's
        # watchdog trips; one as long as the link timeout (seen on CI) starves the host of
        # every STATE, and then link_lost is right — allowed only if this loop saw it.
        allowed = {"", "board_watchdog"}
        if max(steps) >= d.link_timeout_s:
            allowed.add("link_lost")
        assert {r.fault for r in readings} <= allowed, (max(steps), d.stats)
        torques = sorted(r.motor_left_torque_nm for r in readings)
        assert all(abs(x) <= 8.0 for x in torques)  # only ever values the board measured
        assert abs(torques[len(torques) // 2] - 2.0) < 0.1
    finally:
        d.close()


def test_encoder_faults_show_in_the_counts(emu: BoardEmulator) -> None:
    d = SerialRigDriver(emu.path)
    try:
        run(d, 0.05, RigCommand(3.0, 3.0))  # wheels spinning up
        emu.inject_fault("encoder_stuck")
        time.sleep(0.003)
        stuck = run(d, 0.03, RigCommand(3.0, 3.0))[2:]
        assert len({r.encoder_left_counts for r in stuck}) == 1
        assert stuck[-1].encoder_right_counts > stuck[0].encoder_right_counts + 100
        emu.clear_fault("encoder_stuck")
        before = run(d, 0.005)[-1].encoder_left_counts
        emu.inject_fault("encoder_jump")
        after = run(d, 0.005)[-1].encoder_left_counts
        assert after - before > 0.9 * ENCODER_JUMP_COUNTS
    finally:
        d.close()


def test_limit_switch_and_estop_flags_are_visible(emu: BoardEmulator) -> None:
    d = SerialRigDriver(emu.path)
    try:
        s = run(d, 0.02, RigCommand(2.0, 2.0, (0.076, 0.076)))[-1]
        assert s.limit_flags == 0 and not s.estop_pressed
        emu.inject_fault("limit_switch")
        until(d, lambda s: s.limit_flags & 0b10 != 0)  # actuator 0, upper switch
        emu.inject_fault("estop")
        s = until(d, lambda s: s.estop_pressed, RigCommand(2.0, 2.0))
        assert s.motor_left_torque_nm == 0.0  # the e-stop cuts the bridges at once
        emu.clear_fault()
        until(
            d,
            lambda s: not s.estop_pressed and s.limit_flags == 0 and s.motor_left_torque_nm > 1.5,
            RigCommand(2.0, 2.0),
        )
    finally:
        d.close()


def test_handshake_refuses_mismatches_and_silence_in_bounded_time() -> None:
    with BoardEmulator(version=2) as e, pytest.raises(SerialProtocolError, match="v1"):
        SerialRigDriver(e.path)
    with BoardEmulator(actuator_count=3) as e, pytest.raises(SerialProtocolError, match="3 act"):
        SerialRigDriver(e.path, actuator_count=2)
    with BoardEmulator(fault="silent") as e:
        start = time.monotonic()
        with pytest.raises(SerialLinkError, match="no answer"):
            SerialRigDriver(e.path, hello_timeout_s=0.1)
        assert time.monotonic() - start < 0.3


def test_round_trip_latency_over_the_pty(emu: BoardEmulator) -> None:
    """COMMAND out → STATE echoing it back in (in-process emulator thread)."""
    d = SerialRigDriver(emu.path)
    try:
        lat = []
        lost = 0
        for _ in range(300):
            t0 = time.perf_counter()
            d.write(RigCommand(1.0, 1.0))
            seq = d.command_seq
            # Bounded: an echo that never comes (a VM stall tripped the board's watchdog)
            # counts as lost instead of hanging the suite (it once hung CI for minutes).
            while d.read(0.0) and d.echo_seq != seq and time.perf_counter() - t0 < 1.0:
                time.sleep(0)
            if d.echo_seq != seq:
                lost += 1
                continue
            lat.append(time.perf_counter() - t0)
            time.sleep(0.0005)
        assert lost <= 3, f"{lost} of 300 commands never echoed within 1 s"
        lat.sort()
        median_ms, p99_ms = 1e3 * lat[len(lat) // 2], 1e3 * lat[int(0.99 * len(lat))]
        print(f"round trip over pty: median {median_ms:.3f} ms, p99 {p99_ms:.3f} ms")
        assert median_ms < 5.0 and math.isfinite(p99_ms)
    finally:
        d.close()


EMULATOR_PROCESS = """
import argparse, sys
from app.cli import emulator_cmd
p = argparse.ArgumentParser(); sub = p.add_subparsers()
emulator_cmd.add_parser(sub)
args = p.parse_args(sys.argv[1:])
sys.exit(args.func(args))
"""


def test_emulator_as_a_process_prints_its_pty_and_stops_on_sigterm() -> None:
    """``wheelsim emulator --pty --json`` in its own process (its own GIL), as in use."""
    import json
    import os
    import signal
    import subprocess
    import sys

    env = {**os.environ, "PYTHONPATH": os.getcwd()}
    cmd = [sys.executable, "-c", EMULATOR_PROCESS, "emulator", "--pty", "--json", "--seed", "2"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True, env=env)
    try:
        assert proc.stdout is not None
        lines = [proc.stdout.readline() for _ in range(5)]  # the JSON object's lines
        info = json.loads("".join(lines))
        d = SerialRigDriver(info["path"])
        lat = []
        for _ in range(300):
            t0 = time.perf_counter()
            d.write(ONE_NM)
            seq = d.command_seq
            while d.read(0.0) and d.echo_seq != seq:
                time.sleep(0)
            lat.append(time.perf_counter() - t0)
            time.sleep(0.0005)
        lat.sort()
        print(
            f"round trip, emulator process: median {1e3 * lat[150]:.3f} ms, "
            f"p99 {1e3 * lat[297]:.3f} ms"
        )
        d.close()
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=5) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_emulator_command_refuses_an_unknown_fault() -> None:
    import argparse

    from app.cli import emulator_cmd
    from app.cli.errors import UsageError

    p = argparse.ArgumentParser()
    emulator_cmd.add_parser(p.add_subparsers())
    args = p.parse_args(["emulator", "--fault", "gremlins"])
    with pytest.raises(UsageError, match="unknown fault 'gremlins'"):
        args.func(args)


def test_tcp_link_answers_each_command_and_a_new_host_replaces_the_old() -> None:
    """The board listening on loopback TCP: the host opens the ``socket://`` path it
    prints, gets one STATE per COMMAND, and a host that reconnects (a re-armed session)
    is served while the old connection is dropped."""
    with BoardEmulator(LISTEN_TCP, seed=2) as e:
        assert e.path.startswith("socket://127.0.0.1:")
        first = SerialRigDriver(e.path)
        seqs = [s.seq for s in run(first, 0.2)]
        assert len(set(seqs)) > 0.5 * len(seqs)  # fresh STATEs, not one repeated
        first.close()
        second = SerialRigDriver(e.path)  # the handshake succeeds again
        after = run(second, 0.1)
        assert after[-1].fault == ""
        assert after[-1].seq != after[0].seq
        second.close()
