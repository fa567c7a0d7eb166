"""``wheelsim bench soak``: consecutive sessions, each arm → calibrate → home → run → stop.

A clinic's day in minutes: one engine process (as the app keeps it), N sessions one after
the other, each run for S seconds with the virtual rider (sim rig) or a 5 N·m hand push on
both rims that stops above 1.5 m/s and starts again below 1.0 m/s (the serial rig against
the board emulator in its own process).
This is the engine alone, driven as the app drives it (:class:`EngineHandle`); with
``--load web`` the sessions go through the clinic app itself under a clinic's load instead
(:mod:`app.bench_soak_app`).

Every stop that no one asked for is a *spontaneous fault*: the session's record keeps its
code and detail, what the loop was doing (state, missed deadlines and the worst lateness
so far) and the machine's load average. Set-up is
**not** retried: a session whose calibration faults counts as a spontaneous fault.
"""

from __future__ import annotations

import os
import time
from dataclasses import asdict, dataclass, field
from typing import Any

from app.engine_host import EngineError, EngineHandle
from app.fault_bench import (
    PUSH_NM,
    STATE_NAMES,
    BoardProcess,
    bench_config,
    clear_fault_when_quiet,
    wait_state,
)
from engine.codes import STATE_CODES, TELEMETRY_FIELDS

CRUISE_MPS = (1.0, 1.5)
"""The serial rig's hand pushes below the first speed and coasts above the second."""
# drain_telemetry's rows are (seq, *TELEMETRY_FIELDS).
_SPEED_LEFT = 1 + TELEMETRY_FIELDS.index("speed_left_mps")
_SPEED_RIGHT = 1 + TELEMETRY_FIELDS.index("speed_right_mps")


@dataclass
class SoakSession:
    """One session's outcome: ``ok`` or the phase in which it stopped by itself."""

    index: int
    result: str = "ok"
    """``ok``; ``fault in homing`` / ``fault in running``; ``error`` (the bench's own)."""
    fault: str = ""
    """The latched fault's detail in words (``code: what was seen``)."""
    homing_s: float = 0.0
    ran_s: float = 0.0
    context: dict[str, Any] = field(default_factory=dict)


def _snapshot(handle: EngineHandle, t0: float) -> dict[str, Any]:
    """What the loop, the web side and the machine were doing, for a fault's record."""
    st = handle.status()
    return {
        "state": STATE_NAMES.get(st.state, "?"),
        "since_session_start_s": round(time.monotonic() - t0, 3),
        "loop_missed_total": st.missed,
        "loop_jitter_max_us": round(st.jitter_max_us, 1),
        "loop_jitter_p999_us": round(st.jitter_p999_us, 1),
        "loadavg_1min": os.getloadavg()[0],
    }


def _run_one(
    handle: EngineHandle, board: BoardProcess | None, index: int, seconds: float
) -> SoakSession:
    rec = SoakSession(index)
    t0 = time.monotonic()
    reply = handle.command("arm")
    if not reply.accepted:
        rec.result, rec.fault = "error", f"arm refused: {reply.reason}"
        return rec
    try:
        wait_state(handle, "ready", 30.0)
    except EngineError as exc:
        rec.result, rec.fault = "fault in homing", str(exc)
        rec.context = _snapshot(handle, t0)
        return rec
    rec.homing_s = round(time.monotonic() - t0, 3)
    reply = handle.command("start")
    if not reply.accepted:
        rec.result, rec.fault = "error", f"start refused: {reply.reason}"
        return rec
    if board is not None:
        board.call("hand", PUSH_NM, PUSH_NM)
    t_run = time.monotonic()
    end = t_run + seconds
    running = STATE_CODES["running"]
    seen_running = False
    pushing = board is not None
    while time.monotonic() < end:
        handle.beat()
        rows = handle.channel.drain_telemetry()  # as a live page would; keeps the ring current
        if board is not None and rows:
            # A rider who pushes up to a brisk walk and coasts down again: a steady push
            # for a minute would pass the 4 m/s speed limit (a real fault) within 10 s.
            speed = 0.5 * (rows[-1][_SPEED_LEFT] + rows[-1][_SPEED_RIGHT])
            if pushing and speed > CRUISE_MPS[1]:
                board.call("hand", 0.0, 0.0)
                pushing = False
            elif not pushing and speed < CRUISE_MPS[0]:
                board.call("hand", PUSH_NM, PUSH_NM)
                pushing = True
        st = handle.status()
        if st.state == running:
            seen_running = True
        elif seen_running or time.monotonic() - t_run > 5.0:
            time.sleep(0.05)  # the detail follows the code by a few ticks
            _, detail = handle.channel.fault_text()
            rec.result = f"fault in {STATE_NAMES.get(st.state, '?')}"
            rec.fault = detail or STATE_NAMES.get(st.state, "?")
            rec.context = _snapshot(handle, t0)
            break
        time.sleep(0.01)
    rec.ran_s = round(time.monotonic() - t_run, 3)
    if board is not None:
        board.call("hand", 0.0, 0.0)
    return rec


def _settle(handle: EngineHandle) -> None:
    """Back to idle for the next session: stop, or clear a latched fault (authorised, as
    the clinician would) and wait out the controlled stop."""
    handle.beat()
    state = STATE_NAMES.get(handle.status().state, "?")
    if state in ("fault", "estop"):
        time.sleep(1.5)  # the braking ramp and the platform's level delay
        clear_fault_when_quiet(handle)
    else:
        handle.command("stop", authorised=True)
    deadline = time.monotonic() + 10.0
    idle, finished = STATE_CODES["idle"], STATE_CODES["finished"]
    while time.monotonic() < deadline and (state_code := handle.status().state) != idle:
        if state_code == finished:  # a stopped session ends here; arm needs idle (reset)
            handle.command("reset", authorised=True)
        handle.beat()
        time.sleep(0.05)
    time.sleep(1.0)  # the rollers coast down before the next arm


def run_soak(
    rig: str, sessions: int, seconds: float, load: str, progress: Any = None
) -> dict[str, Any]:
    """Run the soak; returns the JSON document (``progress(rec)`` after each session).
    ``load="web"``: through the clinic app under a clinic's load (:mod:`app.bench_soak_app`)."""
    if load == "web":
        from app.bench_soak_app import run_app_soak

        return run_app_soak(rig, sessions, seconds, progress)

    board = BoardProcess(seed=0, rt_priority=70).start() if rig == "serial" else None
    records: list[SoakSession] = []
    started = time.monotonic()
    handle: EngineHandle | None = None
    try:
        handle = EngineHandle(bench_config(board)).start()
        for i in range(sessions):
            rec = _run_one(handle, board, i, seconds)
            records.append(rec)
            if progress is not None:
                progress(rec)
            _settle(handle)
    finally:
        final = handle.stop() if handle is not None else {}
        if board is not None:
            board.stop()
    spontaneous = [r for r in records if r.result.startswith("fault")]
    report = final.get("report", {})
    return {
        "rig": rig,
        "sessions": sessions,
        "seconds": seconds,
        "load": load,
        "wall_s": round(time.monotonic() - started, 1),
        "spontaneous_faults": len(spontaneous),
        "bench_errors": sum(1 for r in records if r.result == "error"),
        "loop": {
            "ticks": report.get("ticks"),
            "missed": report.get("missed"),
            "jitter_us": report.get("jitter_us"),
            "overruns_max_run": report.get("overruns_max_run"),
            "overrun_runs": report.get("overrun_runs", []),
        },
        "driver": final.get("driver", {}),
        "web_load": {},
        "per_session": [asdict(r) for r in records],
    }
