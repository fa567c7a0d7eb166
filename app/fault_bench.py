"""Fault injection, end to end: the engine process on the serial rig against the board emulator.

Each fault runs in a fresh session: a new :class:`BoardProcess` (the
:class:`drivers.serial.emulator.BoardEmulator` on a pty, in its own process so that killing
the engine cannot take it down), a new engine process (:class:`app.engine_host.EngineHandle`,
``rig="serial"``), arm → homing (the calibration sweep, ~4 s) → ready → start, a small
constant push on both hand rims (there is no virtual rider on the serial rig: a real patient
sits there), then the fault. The bench polls the telemetry ring every ~0.5 ms and notes when
it first *saw* each sample, so the figures are upper bounds on the real latencies (they
include the reader's own lag, typically below 1 ms).

Per fault it reports:

- ``detected_ms``: injection → the first telemetry sample in fault/e-stop (for a killed
  engine: → the :class:`EngineHandle` seeing the process dead);
- ``safe_ms``: injection → the first sample from which the commanded torque is 0 on both
  sides for good (for ``app_heartbeat_lost``: the braking ramp has ended at zero; for a
  killed engine: the emulated board's own watchdog has turned its bridges off);
- ``ok``: the safe state was reached within the documented bound (``bound_ms``), plus
  the fault-specific checks in ``notes``. The wire faults (``corrupt``, ``truncate``,
  ``replay``) must not fault the session: ok means the bad frames were counted on both
  sides and the session kept running.

Bounds come from docs/safety.md and docs/serial-protocol.md; every wall-clock bound gets
:data:`OBSERVE_SLACK_MS` for the bench's polling.
"""

from __future__ import annotations

import contextlib
import math
import multiprocessing as mp
import os
import signal
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from multiprocessing.connection import Connection
from typing import Any

from app.engine_host import EngineConfig, EngineError, EngineHandle, SessionSpec
from drivers.serial.emulator import FAULTS as EMULATOR_FAULTS
from drivers.serial.emulator import LISTEN_TCP
from engine.codes import FAULT_CODES, STATE_CODES
from engine.live.channel import Reply

STATE_NAMES = {v: k for k, v in STATE_CODES.items()}
FAULT_NAMES = {v: k for k, v in FAULT_CODES.items()}

# Telemetry row indices: (seq, *TELEMETRY_FIELDS).
_SEQ, _T, _SPEED_L, _SPEED_R, _MOTOR_L, _MOTOR_R, _STATE, _FAULT = 0, 1, 7, 8, 11, 12, 17, 18
_LATENESS = 21  # lateness_us
_RUNNING = float(STATE_CODES["running"])
_HOMING = float(STATE_CODES["homing"])
_SAFE_STATES = (float(STATE_CODES["fault"]), float(STATE_CODES["estop"]))

BOARD_FAULTS: tuple[str, ...] = EMULATOR_FAULTS
"""Faults injected in the emulator (the others are injected in the engine or the app)."""
SWEEP_FAULTS: tuple[str, ...] = ("sweep_encoder_jump", "sweep_torque_overreport", "sweep_link_drop")
"""Board faults injected during homing's calibration sweep, the rollers driven at > 0.5 m/s."""
FAULTS: tuple[str, ...] = (
    *BOARD_FAULTS,
    "estop_command",
    "overrun_storm",
    "app_heartbeat_lost",
    "process_kill",
    *SWEEP_FAULTS,
)
WIRE_FAULTS = ("corrupt", "truncate", "replay")

OBSERVE_SLACK_MS = 3.0
"""Added to every wall-clock bound: the bench polls telemetry every ~0.5 ms from another
process on a shared machine, so it sees a sample up to a few ms after it was written."""
PUSH_NM = 5.0
"""The constant hand-rim push on both sides [N·m] (≈ 17 N at the rim: a gentle roll)."""
WIRE_FAULT_S = 1.0
"""How long the wire faults run [s]."""
STALL_TICKS, STALL_MS = 20, 3.0
"""The overrun storm: busy-wait 3 ms after each of 20 ticks (5 in a row fault)."""
BRAKE_DECEL_MPS2, BRAKE_SETTLE_S, BRAKE_TORQUE_NM = 1.0, 1.0, 2.0
"""Braking ramp defaults (safety.brake_*; docs/safety.md)."""
APP_HEARTBEAT_TIMEOUT_MS = 500.0
BOARD_WATCHDOG_MS = 50.0
LINK_TIMEOUT_MS = 20.0
TICK_MS = 1.0

EXPECTED_CODES: dict[str, tuple[str, ...]] = {
    # Nothing arrives: the supervisor's 5-tick driver heartbeat fires before the driver's
    # 20 ms link timeout; either is right.
    "link_drop": ("driver_heartbeat_lost", "link_lost"),
    "silent": ("driver_heartbeat_lost", "link_lost"),
    "encoder_stuck": ("encoder_stale",),
    "encoder_jump": ("encoder_jump",),
    "torque_overreport": ("torque_limit",),
    "sweep_encoder_jump": ("encoder_jump",),
    "sweep_torque_overreport": ("torque_limit",),
    "sweep_link_drop": ("driver_heartbeat_lost", "link_lost"),
    "limit_switch": ("limit_switch",),
    "estop": ("estop_input",),
    "estop_command": ("estop_command",),
    "overrun_storm": ("deadline_overrun",),
    "app_heartbeat_lost": ("app_heartbeat_lost",),
}
BOUND_MS: dict[str, float] = {
    "link_drop": LINK_TIMEOUT_MS + TICK_MS,
    "silent": LINK_TIMEOUT_MS + TICK_MS,
    "encoder_stuck": 50.0 + 2 * TICK_MS,  # encoder_stale_s frozen at > 0.1 m/s
    "encoder_jump": 2 * TICK_MS,  # the next STATE, the next tick
    "torque_overreport": 2 * TICK_MS,
    "sweep_encoder_jump": 2 * TICK_MS,
    "sweep_torque_overreport": 2 * TICK_MS,
    "sweep_link_drop": LINK_TIMEOUT_MS + TICK_MS,
    "limit_switch": 2 * TICK_MS,
    "estop": 2 * TICK_MS,
    "estop_command": 2 * TICK_MS,  # also checked in ticks from the reply's tick
    "overrun_storm": 5 * (STALL_MS + TICK_MS),  # the 5th overrun in a row
    "process_kill": BOARD_WATCHDOG_MS + TICK_MS,  # the board's watchdog, from the last command
}
"""Documented bound on ``safe_ms`` (``app_heartbeat_lost``: computed from the speed)."""


@dataclass
class FaultRow:
    fault: str
    detected_ms: float | None = None
    safe_ms: float | None = None
    ok: bool = False
    bound_ms: float | None = None
    code: str = ""
    """The fault code latched (or ``-`` when the session must keep running)."""
    notes: list[str] = field(default_factory=list)
    counts: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


# ---------------------------------------------------------------------- the board process
def _board_main(
    conn: Connection, seed: int, rt_priority: int, cpu: int | None, url: str | None
) -> None:
    """Entry point of the board process: the emulator thread plus a command server."""
    from drivers.serial.emulator import BoardEmulator

    notes: list[str] = []
    if cpu is not None:
        try:
            if cpu in os.sched_getaffinity(0):
                os.sched_setaffinity(0, {cpu})
        except OSError as exc:
            notes.append(f"not pinned: {exc}")
    if rt_priority > 0:
        try:  # the emulator thread inherits the policy: a board runs on time
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(rt_priority))
        except (PermissionError, OSError) as exc:
            notes.append(f"SCHED_FIFO not permitted: {exc}")
    emu = BoardEmulator(url, seed=seed)
    emu.start()
    conn.send({"path": emu.path, "notes": notes})
    try:
        while True:
            try:
                op, args = conn.recv()
            except EOFError:
                break
            if op == "stop":
                break
            try:
                conn.send(_board_op(emu, op, args))
            except Exception as exc:  # answered, never kills the board
                conn.send({"error": f"{exc.__class__.__name__}: {exc}"})
    finally:
        emu.stop()
        conn.close()


def _board_op(emu: Any, op: str, args: tuple[Any, ...]) -> dict[str, Any]:
    board = emu.board
    t0 = time.monotonic() - emu.now_s()  # the board clock's origin, on CLOCK_MONOTONIC
    if op == "inject":
        emu.inject_fault(args[0], args[1])
        return {"t_ns": time.monotonic_ns()}
    if op == "clear":
        emu.clear_fault(args[0])
        return {}
    if op == "hand":
        emu.apply_hand_torque_nm(args[0], args[1])
        return {}
    if op == "snapshot":
        return {
            "motor_torque_nm": emu.motor_torque_nm,
            "bridges_on": board.bridges_on,
            "watchdog_tripped": board.watchdog_tripped,
            "tripped_at_s": t0 + board.tripped_at_s,
            "last_command_s": t0 + board.last_command_s,
            "counts": dict(emu.counts),
            "board_counts": dict(board.counts),
            "decoder": dict(emu.decoder_counts),
        }
    if op == "wait_motors_off":
        deadline = time.monotonic() + float(args[0])
        while time.monotonic() < deadline:
            if not board.bridges_on and emu.motor_torque_nm == (0.0, 0.0):
                return {"t_ns": time.monotonic_ns(), **_board_op(emu, "snapshot", ())}
            time.sleep(0.0002)
        return {"t_ns": None, **_board_op(emu, "snapshot", ())}
    raise ValueError(f"unknown board operation {op!r}")


class BoardProcess:
    """The board emulator in its own process, driven over a pipe.

    ``url`` is the board side of the link: by default a loopback TCP port (``path`` is then
    ``socket://127.0.0.1:PORT``), ``None`` for a pseudo-terminal (see
    :class:`drivers.serial.emulator.BoardEmulator`)."""

    def __init__(
        self,
        seed: int = 0,
        rt_priority: int = 70,
        cpu: int | None = 0,
        url: str | None = LISTEN_TCP,
    ) -> None:
        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self.process = ctx.Process(
            target=_board_main, args=(child, seed, rt_priority, cpu, url), daemon=True
        )
        self.path = ""
        self.notes: list[str] = []

    def start(self, timeout_s: float = 20.0) -> BoardProcess:
        self.process.start()
        if not self._conn.poll(timeout_s):
            self.stop()
            raise EngineError("the board emulator did not start in time")
        msg = self._conn.recv()
        self.path = str(msg["path"])
        self.notes = list(msg["notes"])
        return self

    def call(self, op: str, *args: Any, timeout_s: float = 5.0) -> dict[str, Any]:
        self._conn.send((op, args))
        if not self._conn.poll(timeout_s):
            raise EngineError(f"the board emulator did not answer {op!r}")
        reply: dict[str, Any] = self._conn.recv()
        if "error" in reply:
            raise EngineError(f"board emulator: {reply['error']}")
        return reply

    def stop(self) -> None:
        if self.process.is_alive():
            with contextlib.suppress(OSError, ValueError):
                self._conn.send(("stop", ()))
            self.process.join(5.0)
        if self.process.is_alive():
            self.process.kill()
            self.process.join(5.0)
        self._conn.close()

    def __enter__(self) -> BoardProcess:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


# --------------------------------------------------------------------------- telemetry
class Watch:
    """Drains telemetry, noting when each sample was first seen [monotonic ns]."""

    def __init__(self, handle: EngineHandle, beating: bool = True) -> None:
        self.handle = handle
        self.beating = beating
        self.rows: list[tuple[int, tuple[float, ...]]] = []
        handle.channel.drain_telemetry(10**7)  # from here on
        self.lost_at_start = handle.channel.lost_samples

    def poll(self) -> None:
        if self.beating:
            self.handle.beat()
        now = time.monotonic_ns()
        for row in self.handle.channel.drain_telemetry():
            self.rows.append((now, row))

    def run_until(
        self, done: Callable[[], bool], timeout_s: float, period_s: float = 0.0005
    ) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.poll()
            if done():
                return True
            time.sleep(period_s)
        self.poll()
        return done()

    def wait(self, seconds: float) -> None:
        self.run_until(lambda: False, seconds)

    def engine_clock_offset_ns(self) -> float:
        """The engine loop's time zero on CLOCK_MONOTONIC [ns], on a rig on its own clock
        (a tick's ``t_s`` is its wake-up since the loop started): the least (seen − t_s)
        over every sample, i.e. the reader's best case, within about its polling period."""
        return min(seen - row[_T] * 1e9 for seen, row in self.rows)

    def after(self, t_ns: int) -> list[tuple[int, tuple[float, ...]]]:
        return [(s, r) for s, r in self.rows if s >= t_ns]

    def latest(self) -> tuple[float, ...] | None:
        return self.rows[-1][1] if self.rows else None

    @property
    def lost(self) -> int:
        return self.handle.channel.lost_samples - self.lost_at_start


def state_name(row: tuple[float, ...]) -> str:
    return STATE_NAMES.get(int(row[_STATE]), "?")


def fault_name(row: tuple[float, ...]) -> str:
    return FAULT_NAMES.get(int(row[_FAULT]), "")


def _first_fault(rows: Sequence[tuple[int, tuple[float, ...]]]) -> int | None:
    for i, (_, row) in enumerate(rows):
        if row[_STATE] in _SAFE_STATES:
            return i
    return None


def _zero_for_good(rows: Sequence[tuple[int, tuple[float, ...]]], start: int) -> int | None:
    """Index of the first sample from ``start`` after which both torques stay exactly 0."""
    first: int | None = None
    for i in range(start, len(rows)):
        row = rows[i][1]
        if row[_MOTOR_L] == 0.0 and row[_MOTOR_R] == 0.0:
            if first is None:
                first = i
        else:
            first = None
    return first


# ------------------------------------------------------------------------------ session
class SetupError(EngineError):
    """The session failed before the fault was injected (retried, see :data:`ATTEMPTS`:
    a stall of a shared machine can spoil the 4 s calibration sweep)."""


@dataclass
class Session:
    board: BoardProcess | None
    handle: EngineHandle
    watch: Watch


def wait_state(handle: EngineHandle, state: str, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    want = STATE_CODES[state]
    first_tick = handle.status().tick + 10  # the status is published every 10 ticks
    while time.monotonic() < deadline:
        handle.beat()
        st = handle.status()
        if st.tick <= first_tick:  # still from before the command
            time.sleep(0.005)
            continue
        if st.state == want:
            return
        calibration_failed = FAULT_CODES["calibration_failed"]
        if state == "ready" and st.state == STATE_CODES["fault"] and st.fault == calibration_failed:
            raise EngineError("the calibration failed: calibration_failed latched")
        if st.state in (STATE_CODES["fault"], STATE_CODES["estop"]) and state != "fault":
            break
        if state == "ready" and st.state == STATE_CODES["idle"]:  # armed, then idle again
            raise EngineError("the calibration failed: back to idle")
        if not handle.alive:
            raise EngineError(f"the engine died: {handle.exit_reason()}")
        time.sleep(0.01)
    st = handle.status()
    time.sleep(0.05)  # the fault's detail is published a few ticks after its code
    _, detail = handle.channel.fault_text()
    raise EngineError(
        f"the engine did not reach {state} within {timeout_s:g} s "
        f"(state {STATE_NAMES.get(st.state, '?')}, fault "
        + (detail if detail and st.fault else FAULT_NAMES.get(st.fault, "-"))
        + ")"
    )


SIM_FAULTS = ("estop_command", "overrun_storm", "app_heartbeat_lost")
"""Engine- and app-side faults: run on the sim rig with the virtual rider (no board needed)."""


def clear_fault_when_quiet(handle: EngineHandle, timeout_s: float = 5.0) -> Reply:
    """Clear the latched fault as a clinician would, retrying while the supervisor still
    sees its cause (it needs ``clear_quiet_s`` without a breach; a stall on a shared machine
    can overrun a deadline meanwhile); beats the app heartbeat throughout. Returns the
    last reply, accepted or not."""
    deadline = time.monotonic() + timeout_s
    while True:
        handle.beat()
        reply = handle.command("clear_fault", authorised=True)
        if reply.accepted or "cause still present" not in reply.reason:
            return reply
        if time.monotonic() >= deadline:
            return reply
        time.sleep(0.05)


HOST_STALL_FAULTS = ("calibration failed", "fault deadline_overrun")
"""Set-up failures a stall of a shared machine causes (a spoilt sweep; overruns in a row
while homing): the supervisor was right to stop, and a clinician would clear and re-arm."""


def arm_until_ready(handle: EngineHandle, attempts: int = 3) -> int:
    """Arm and wait for ready, clearing and re-arming after a set-up failure a host stall
    causes (:data:`HOST_STALL_FAULTS`); any other failure raises at once. Returns the
    attempts used."""
    for attempt in range(1, attempts + 1):
        reply = handle.command("arm")
        if not reply.accepted:
            raise EngineError(f"arm refused: {reply.reason}")
        try:
            wait_state(handle, "ready", 30.0)
            return attempt
        except EngineError as exc:
            if not any(why in str(exc) for why in HOST_STALL_FAULTS) or attempt == attempts:
                raise
            print(f"arm_until_ready: attempt {attempt} failed: {exc}", file=sys.stderr)
            clear_fault_when_quiet(handle)
    return attempts


def bench_config(
    board: BoardProcess | None, seed: int = 0, test_hooks: bool = False
) -> EngineConfig:
    """The engine for a bench: the serial rig on ``board`` (no virtual rider: the bench
    pushes through the board), else the sim rig with the steady virtual rider."""
    return EngineConfig(
        rig="serial" if board is not None else "sim",
        port=board.path if board is not None else None,
        cpu=1,
        test_hooks=test_hooks,
        session=SessionSpec(rider=None if board is not None else "steady", seed=seed),
    )


@contextlib.contextmanager
def live_session(
    rig: str = "serial", seed: int = 0, push_nm: float = PUSH_NM, board_rt: int = 70
) -> Any:
    """A running session (serial: against a fresh board process, a constant hand push;
    sim: with the virtual rider); cleans everything up."""
    board = BoardProcess(seed=seed, rt_priority=board_rt).start() if rig == "serial" else None
    handle: EngineHandle | None = None
    try:
        handle = EngineHandle(bench_config(board, seed, test_hooks=True)).start()
        try:
            arm_until_ready(handle)
            reply = handle.command("start")
            if not reply.accepted:
                raise EngineError(f"start refused: {reply.reason}")
            wait_state(handle, "running", 5.0)
        except EngineError as exc:
            raise SetupError(str(exc)) from None
        if board is not None:
            board.call("hand", push_nm, push_nm)
        yield Session(board, handle, Watch(handle))
    finally:
        if handle is not None:
            handle.stop()
        if board is not None:
            board.stop()


@contextlib.contextmanager
def sweep_session(seed: int = 0) -> Any:
    """The serial rig armed against a fresh board process, in homing's calibration sweep
    with the rollers driven faster than 0.5 m/s; cleans everything up."""
    board = BoardProcess(seed=seed).start()
    handle: EngineHandle | None = None
    try:
        handle = EngineHandle(bench_config(board, seed, test_hooks=True)).start()
        watch = Watch(handle)
        reply = handle.command("arm")
        if not reply.accepted:
            raise SetupError(f"arm refused: {reply.reason}")

        def sweeping() -> bool:
            last = watch.latest()
            return last is not None and last[_STATE] == _HOMING and last[_SPEED_L] > 0.5

        if not watch.run_until(sweeping, 5.0):
            last = watch.latest()
            got = "no telemetry" if last is None else f"{state_name(last)} {fault_name(last)}"
            raise SetupError(f"the sweep did not reach 0.5 m/s ({got})")
        yield Session(board, handle, watch)
    finally:
        if handle is not None:
            handle.stop()
        board.stop()


def run_sweep_fault(s: Session, name: str) -> FaultRow:
    """A board fault during the sweep: the supervisor's checks run there as in a session."""
    fault = name.removeprefix("sweep_")
    inj = _inject_board(s, fault)
    s.watch.run_until(lambda: _first_fault(s.watch.after(inj)) is not None, 1.0)
    s.watch.wait(0.1)
    return _fault_row(name, s, inj, BOUND_MS[name])


# ------------------------------------------------------------------------------- faults
def _fault_row(name: str, s: Session, inj_ns: int, bound_ms: float) -> FaultRow:
    """Common evaluation: detection, zero torque for good, the expected code."""
    row = FaultRow(name, bound_ms=bound_ms)
    rows = s.watch.after(inj_ns)
    i = _first_fault(rows)
    if i is None:
        row.notes.append("no fault/e-stop state in telemetry")
        last = s.watch.latest()
        if last is not None:
            row.notes.append(f"last state {state_name(last)}")
        return row
    seen_ns, frow = rows[i]
    row.code = fault_name(frow) or state_name(frow)
    # On the serial rig each tick is dated on CLOCK_MONOTONIC by the engine itself; a
    # sample's "seen" time adds the bench's own lag, which on a busy machine (this process
    # is an ordinary one) reached 7 ms for a fault the engine had met in one tick.
    offset = s.watch.engine_clock_offset_ns() if s.board is not None else None

    def when_ns(k: int) -> float:
        return rows[k][0] if offset is None else rows[k][1][_T] * 1e9 + offset

    row.detected_ms = (when_ns(i) - inj_ns) * 1e-6
    row.counts["detected_ticks"] = int(frow[_SEQ] - rows[0][1][_SEQ]) if rows else 0
    row.counts["seen_by_bench_ms"] = round((seen_ns - inj_ns) * 1e-6, 3)
    z = _zero_for_good(rows, i)
    if z is None:
        row.notes.append("commanded torque never stayed at zero")
        return row
    row.safe_ms = (when_ns(z) - inj_ns) * 1e-6
    row.counts["zero_after_fault_ticks"] = int(rows[z][1][_SEQ] - frow[_SEQ])
    expected = EXPECTED_CODES.get(name, ())
    code_ok = not expected or row.code in expected
    if not code_ok:
        row.notes.append(f"latched {row.code}, expected {' or '.join(expected)}")
    tail_ok = all(r[_STATE] in _SAFE_STATES for _, r in rows[i:])
    if not tail_ok:
        row.notes.append("left the fault state without a clear")
    row.ok = code_ok and tail_ok and row.safe_ms <= bound_ms + OBSERVE_SLACK_MS
    return row


def _inject_board(s: Session, fault: str, duration_s: float | None = None) -> int:
    s.watch.poll()
    before = time.monotonic_ns()
    reply = _board(s).call("inject", fault, duration_s)
    # The board injects between our send and its answer: take the send time (the larger
    # figure), so the latency is never understated.
    del reply
    return before


def _settled(s: Session, seconds: float = 0.3) -> None:
    """Run the session for a while with the push on, and check it is still running."""
    s.watch.wait(seconds)
    last = s.watch.latest()
    if last is None or last[_STATE] != _RUNNING:
        got = "no telemetry" if last is None else f"{state_name(last)} {fault_name(last)}"
        raise SetupError(f"the session was not running before the injection ({got})")


def _board(s: Session) -> BoardProcess:
    assert s.board is not None, "this fault needs the serial rig"
    return s.board


def run_board_fault(s: Session, fault: str) -> FaultRow:
    _settled(s, CONTROL_S)
    if fault == "encoder_stuck":
        # encoder_stale needs a speed estimate above 0.1 m/s: let the push roll the chair.
        s.watch.run_until(lambda: (s.watch.latest() or (0.0,) * 24)[_SPEED_L] > 0.2, 5.0)
    inj = _inject_board(s, fault)
    s.watch.run_until(lambda: _first_fault(s.watch.after(inj)) is not None, 1.0)
    s.watch.wait(0.1)  # the samples after the fault: torque must stay at zero
    row = _fault_row(fault, s, inj, BOUND_MS[fault])
    if fault in ("silent", "link_drop", "estop"):
        snap = _board(s).call("wait_motors_off", 1.0)  # link_drop lasts 0.3 s
        if snap["t_ns"] is None:
            row.ok = False
            row.notes.append("the board's own drives stayed on")
        else:
            row.counts["board_off_ms"] = round((snap["t_ns"] - inj) * 1e-6)
    return row


STALL_MS = 5.0
"""A wake-up this late (host loop) or a pass this late (board emulator) in a wire fault's
window makes a stopped session inconclusive: five ticks without a fresh reading trip the
driver heartbeat whatever the frames were, and a burst of stale readings after a stall is
the machine's, not the fault's (the same rule as tests/drivers/test_emulator.py)."""


def _stalls_in(s: Session, rows: list[tuple[int, Any]], stalls_before: int) -> str:
    """Why a wire-fault window cannot be judged ('' when it can)."""
    late_ms = max((float(r[_LATENESS]) * 1e-3 for _, r in rows), default=0.0)
    stalls = int(_board(s).call("snapshot")["board_counts"]["stalls_not_counted"])
    why = []
    if late_ms >= STALL_MS:
        why.append(f"the host loop woke {late_ms:.0f} ms late")
    if stalls > stalls_before:
        why.append(f"the board emulator stalled {stalls - stalls_before}× (≥ 5 ms)")
    return " and ".join(why)


CONTROL_S = 5.0
"""Before a wire or board fault, the serial session must run this long cleanly with the
push on (about four times the fault's window): a session that stops without any fault
cannot show what the fault does (a spoilt set-up, retried up to :data:`ATTEMPTS` times)."""


def run_wire_fault(s: Session, fault: str) -> FaultRow:
    _settled(s, CONTROL_S)
    row = FaultRow(fault, bound_ms=None, code="-")
    stalls_before = int(_board(s).call("snapshot")["board_counts"]["stalls_not_counted"])
    inj = _inject_board(s, fault, WIRE_FAULT_S)
    s.watch.wait(WIRE_FAULT_S + 0.3)
    rows = s.watch.after(inj)
    bad = [r for _, r in rows if r[_STATE] != _RUNNING]
    snap = _board(s).call("snapshot")
    injected = {"corrupt": "corrupted", "truncate": "truncated", "replay": "replayed"}[fault]
    row.counts["injected"] = int(snap["counts"][injected])
    row.counts["samples"] = len(rows)
    if bad:
        row.code = fault_name(bad[0]) or state_name(bad[0])
        first_bad_ns = next(t for t, r in rows if r[_STATE] != _RUNNING)
        row.detected_ms = (first_bad_ns - inj) * 1e-6
        row.notes.append(f"the session left running: {row.code}")
        stalled = _stalls_in(s, [(t, r) for t, r in rows if t <= first_bad_ns], stalls_before)
        if stalled:
            row.notes.insert(0, f"inconclusive: {stalled} in the window")
    row.ok = not bad and row.counts["injected"] > 0 and len(rows) > 0
    return row


def _wire_counts(row: FaultRow, final: dict[str, Any]) -> None:
    """The driver's reject counters, from the engine's final report."""
    link = final.get("driver", {})
    key = {
        "corrupt": ("crc_errors", "malformed"),
        "truncate": ("malformed", "crc_errors", "oversize"),
        "replay": ("duplicates", "stale"),
    }[row.fault]
    counted = sum(int(link.get(k, 0)) for k in key)
    row.counts["host_rejected"] = counted
    for k in key:
        row.counts[f"host_{k}"] = int(link.get(k, 0))
    if counted == 0:
        row.ok = False
        row.notes.append("the host counted no rejected frames")


def run_estop_command(s: Session) -> FaultRow:
    _settled(s)
    s.watch.poll()
    inj = time.monotonic_ns()
    reply = s.handle.command("estop")
    s.watch.run_until(lambda: _first_fault(s.watch.after(inj)) is not None, 1.0)
    s.watch.wait(0.1)
    row = _fault_row("estop_command", s, inj, BOUND_MS["estop_command"])
    # Ticks from the one that picked the command up (the reply says which) to zero torque.
    rows = [r for _, r in s.watch.after(inj)]
    after_pickup = [r for r in rows if r[_SEQ] >= reply.tick]
    zero_seq = next(
        (r[_SEQ] for r in after_pickup if r[_MOTOR_L] == 0.0 and r[_MOTOR_R] == 0.0), None
    )
    if not reply.accepted or zero_seq is None:
        row.ok = False
        row.notes.append(f"reply {reply.reason!r}, zero-torque sample {zero_seq}")
        return row
    ticks = int(zero_seq - reply.tick)
    row.counts["pickup_seq"] = reply.tick
    row.counts["ticks_to_zero"] = ticks
    nonzero = [r for r in after_pickup if r[_SEQ] >= zero_seq and (r[_MOTOR_L] or r[_MOTOR_R])]
    if ticks > 2 or nonzero:
        row.ok = False
        row.notes.append(f"{ticks} ticks to zero torque, {len(nonzero)} non-zero after")
    else:
        # The e-stop bound is in ticks from the pick-up; the wall figure includes the app's
        # queueing and the bench's polling.
        row.ok = row.code == "estop_command" and not [
            r for r in after_pickup if r[_STATE] not in _SAFE_STATES
        ]
    row.bound_ms = None
    row.notes.append(f"{ticks} ticks from pick-up (seq {reply.tick}) to zero torque (bound 2)")
    return row


def run_overrun_storm(s: Session) -> FaultRow:
    _settled(s)
    s.watch.poll()
    inj = time.monotonic_ns()
    reply = s.handle.command("test_stall", (STALL_TICKS, STALL_MS))
    if not reply.accepted:
        return FaultRow("overrun_storm", notes=[reply.reason])
    s.watch.run_until(lambda: _first_fault(s.watch.after(inj)) is not None, 1.0)
    s.watch.wait(0.1)
    row = _fault_row("overrun_storm", s, inj, BOUND_MS["overrun_storm"])
    # The documented bound is in ticks: the 5th overrun in a row, counted from the tick that
    # picked the command up (the reply says which); wall time adds the stalls themselves.
    rows = [r for _, r in s.watch.after(inj)]
    fault_seq = next((r[_SEQ] for r in rows if r[_STATE] in _SAFE_STATES), None)
    if fault_seq is not None and row.safe_ms is not None:
        ticks = int(fault_seq - reply.tick)
        row.counts["ticks_to_fault"] = ticks
        row.ok = row.code == "deadline_overrun" and ticks <= 6 and row.safe_ms < 1000.0
        row.notes.append(f"{ticks} ticks from pick-up to the fault (bound 5 overruns + 1)")
        row.bound_ms = None
    return row


def run_app_heartbeat_lost(s: Session) -> FaultRow:
    _settled(s)
    s.watch.run_until(lambda: (s.watch.latest() or (0.0,) * 24)[_SPEED_L] > 0.2, 5.0)
    # The heartbeat agent stands still (SIGSTOP): what the engine sees when the web side is
    # gone (the agent then stops beating by itself; tests/live/test_heartbeat_agent.py
    # kills and stops a real web side). Our progress beats go on, as a live app's would.
    agent = s.handle.agent
    assert agent is not None and agent.pid is not None
    os.kill(agent.pid, signal.SIGSTOP)
    s.watch.poll()
    inj = time.monotonic_ns()
    s.watch.run_until(lambda: _first_fault(s.watch.after(inj)) is not None, 2.0)
    rows = s.watch.after(inj)
    i = _first_fault(rows)
    row = FaultRow("app_heartbeat_lost")
    if i is None:
        row.notes.append("no fault after the heartbeat stopped")
        os.kill(agent.pid, signal.SIGCONT)
        return row
    v0 = max(abs(rows[i][1][_SPEED_L]), abs(rows[i][1][_SPEED_R]))
    ramp_ms = 1e3 * (v0 / BRAKE_DECEL_MPS2 + BRAKE_SETTLE_S)
    bound = APP_HEARTBEAT_TIMEOUT_MS + TICK_MS + ramp_ms
    # Wait out the ramp (still no beat: the clinic is gone), then beat again.
    s.watch.run_until(
        lambda: (
            _zero_for_good(s.watch.after(inj), i) is not None
            and (time.monotonic_ns() - inj) * 1e-9 > bound * 1e-3 + 0.05
        ),
        bound * 1e-3 + 1.0,
    )
    row = _fault_row("app_heartbeat_lost", s, inj, bound)
    rows = s.watch.after(inj)
    ramp = rows[i:]
    driving = [
        r
        for _, r in ramp
        if r[_MOTOR_L] * r[_SPEED_L] > 0.0
        or r[_MOTOR_R] * r[_SPEED_R] > 0.0
        or max(abs(r[_MOTOR_L]), abs(r[_MOTOR_R])) > BRAKE_TORQUE_NM + 1e-9
    ]
    braked = [r for _, r in ramp if r[_MOTOR_L] != 0.0 or r[_MOTOR_R] != 0.0]
    row.counts["ramp_ticks"] = len(braked)
    row.counts["v0_mmps"] = round(v0 * 1e3)
    if driving:
        row.ok = False
        row.notes.append(f"{len(driving)} ramp samples drove the wheel or exceeded 2 N·m")
    if not braked:
        row.ok = False
        row.notes.append("no braking ramp: the torque went straight to zero")
    # Never auto-resume: the clinic comes back, the session stays stopped.
    os.kill(agent.pid, signal.SIGCONT)
    back = time.monotonic_ns()
    s.watch.wait(0.6)
    resumed = [r for _, r in s.watch.after(back) if r[_STATE] not in _SAFE_STATES]
    moving = [r for _, r in s.watch.after(back) if r[_MOTOR_L] or r[_MOTOR_R]]
    if resumed or moving:
        row.ok = False
        row.notes.append("resumed after the heartbeat came back")
    else:
        row.notes.append("no auto-resume after beating again")
    return row


def run_process_kill(s: Session) -> FaultRow:
    _settled(s)
    row = FaultRow("process_kill", bound_ms=BOUND_MS["process_kill"], code="board_watchdog")
    before = _board(s).call("snapshot")
    row.counts["board_torque_before_mnm"] = round(1e3 * max(map(abs, before["motor_torque_nm"])))
    pid = s.handle.process.pid
    assert pid is not None
    kill_ns = time.monotonic_ns()
    os.kill(pid, signal.SIGKILL)
    while s.handle.alive and time.monotonic_ns() - kill_ns < 2e9:
        time.sleep(0.0002)
    dead_ns = time.monotonic_ns()
    snap = _board(s).call("wait_motors_off", 0.5)
    if s.handle.alive:
        row.notes.append("the EngineHandle did not see the process die")
        return row
    row.detected_ms = (dead_ns - kill_ns) * 1e-6
    exit_reason = s.handle.exit_reason()
    row.notes.append(f"EngineHandle: {exit_reason} (session interrupted)")
    if not snap["watchdog_tripped"]:
        row.notes.append("the board's watchdog did not trip")
        return row
    trip_s, last_cmd_s = snap["tripped_at_s"], snap["last_command_s"]
    row.safe_ms = trip_s * 1e3 - kill_ns * 1e-6
    row.counts["watchdog_after_last_command_ms"] = round((trip_s - last_cmd_s) * 1e3, 1)
    off = snap["t_ns"] is not None and snap["motor_torque_nm"] == (0.0, 0.0)
    row.ok = (
        off
        and row.safe_ms <= BOUND_MS["process_kill"] + OBSERVE_SLACK_MS
        and s.handle.process.exitcode == -signal.SIGKILL
    )
    return row


ATTEMPTS = 3
"""A fault is run up to this many times, each in a fresh session, while its set-up fails
or its row is inconclusive (a stall of the shared machine in its window): only then is it
not judged. Every attempt is in the row's notes; an attempt that misbehaved with no stall
ends the runs at once and the row fails."""


def _inconclusive(row: FaultRow) -> bool:
    return bool(row.notes) and row.notes[0].startswith("inconclusive")


def run_fault(name: str, seed: int = 0) -> FaultRow:
    """One fault in a fresh session, retried while it cannot be judged (:data:`ATTEMPTS`);
    never raises for a fault that misbehaves (row not ok). A row that stays unjudged is
    not ok, and says why, first in its notes (``set-up failed`` or ``inconclusive``)."""
    if name not in FAULTS:
        raise ValueError(f"unknown fault {name!r}; known: {', '.join(FAULTS)}")
    t0 = time.monotonic()
    spoilt: list[str] = []
    spontaneous: set[str] = set()  # codes a set-up's control window stopped with by itself
    row = FaultRow(name)
    for attempt in range(ATTEMPTS):
        try:
            row = _run_once(name, seed + attempt)
        except SetupError as exc:
            spoilt.append(f"set-up: {exc}")
            spontaneous.update(c for c in FAULT_CODES if f"(fault {c})" in str(exc))
            row = FaultRow(name, notes=[f"set-up failed {len(spoilt)}×: {exc}"])
            continue
        except EngineError as exc:
            row = FaultRow(name, notes=[f"session failed: {exc}"])
            break
        if not row.ok and row.code in spontaneous and not _inconclusive(row):
            # A set-up's control window already saw the session stop with this very code,
            # no fault injected: here it cannot be told from the fault's effect.
            row.notes.insert(0, f"inconclusive: the session stopped with {row.code} by itself")
        if not _inconclusive(row):
            break
        spoilt.append(row.notes[0])
    if spoilt:
        row.notes.append(f"{len(spoilt)} attempt(s) not judged: {'; '.join(spoilt)}")
    row.counts["attempts"] = min(len(spoilt) + 1, ATTEMPTS)
    row.counts["session_s"] = round(time.monotonic() - t0)
    return row


def _run_once(name: str, seed: int) -> FaultRow:
    if name in SWEEP_FAULTS:
        with sweep_session(seed) as s:
            return run_sweep_fault(s, name)
    rig = "sim" if name in SIM_FAULTS else "serial"
    with live_session(rig=rig, seed=seed) as s:
        if name in WIRE_FAULTS:
            row = run_wire_fault(s, name)
        elif name in BOARD_FAULTS:
            row = run_board_fault(s, name)
        elif name == "estop_command":
            row = run_estop_command(s)
        elif name == "overrun_storm":
            row = run_overrun_storm(s)
        elif name == "app_heartbeat_lost":
            row = run_app_heartbeat_lost(s)
        else:
            row = run_process_kill(s)
        if s.watch.lost:
            row.notes.append(f"{s.watch.lost} telemetry samples lost by the reader")
        handle = s.handle
    if name in WIRE_FAULTS:
        _wire_counts(row, handle.final)
    return row


def run_bench(
    names: Sequence[str] | None = None,
    seed: int = 0,
    progress: Callable[[str], None] | None = None,
) -> list[FaultRow]:
    rows: list[FaultRow] = []
    for name in names or FAULTS:
        if progress is not None:
            progress(name)
        rows.append(run_fault(name, seed))
    return rows


def fmt_ms(value: float | None) -> float:
    return math.nan if value is None else round(value, 1)
