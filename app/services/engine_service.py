"""The web app's side of the real-time engine: start it, beat its heartbeat, send commands.

The engine runs in its own process (:mod:`app.engine_host`); this class wraps one
:class:`~app.engine_host.EngineHandle` for the async app. The command ring has a single
producer, so every command goes through one lock, in a worker thread (a command waits up to
a second for its reply and must not hold up the event loop). The heartbeat comes from a
dedicated thread every 20 ms: if this process dies or hangs, the beats stop and the engine
brakes to a controlled stop after its app-heartbeat timeout, never resuming on its own.
"""

from __future__ import annotations

import asyncio
import logging
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from app.engine_host import EngineConfig, EngineError, EngineHandle, SessionSpec
from app.services.loop_figures import jitter_figures
from engine.live.channel import TELEMETRY_FIELDS, Channel, Reply
from engine.live.loop import FAULT_CODES, STATE_CODES

log = logging.getLogger(__name__)

STATE_NAMES = {code: name for name, code in STATE_CODES.items()}
FAULT_NAMES = {code: name for name, code in FAULT_CODES.items()} | {0: ""}
HEARTBEAT_PERIOD_S = 0.02
RECENT_TICKS = 10_000
"""Health's loop figures cover the last 10 000 ticks (10 s at 1 kHz)."""


def state_name(code: float) -> str:
    return STATE_NAMES.get(int(code), f"unknown({int(code)})")


def fault_name(code: float) -> str:
    return FAULT_NAMES.get(int(code), f"unknown({int(code)})")


@dataclass(frozen=True)
class CommandOutcome:
    accepted: bool
    reason: str
    state: str


class EngineService:
    """One engine process for the app's lifetime (restarted if it dies)."""

    def __init__(self, cfg: EngineConfig, on_death: Callable[[str], None] | None = None) -> None:
        self.cfg = cfg
        self.handle: EngineHandle | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._beater: threading.Thread | None = None
        self.on_death = on_death
        self.started_at = 0.0
        self.restarts = 0
        self.last_error = ""
        self.heartbeat_realtime = False
        """Whether the heartbeat thread got SCHED_FIFO (see :func:`_raise_thread_priority`)."""

    # -- life cycle ------------------------------------------------------------------------
    def start_blocking(self) -> None:
        self.handle = EngineHandle(self.cfg).start()
        self.started_at = time.monotonic()
        self._stop.clear()
        self._beater = threading.Thread(target=self._beat_loop, name="engine-heartbeat")
        self._beater.daemon = True
        self._beater.start()

    async def start(self) -> None:
        await asyncio.to_thread(self.start_blocking)

    def stop_blocking(self) -> dict[str, Any]:
        self._stop.set()
        if self._beater is not None:
            self._beater.join(2.0)
        handle, self.handle = self.handle, None
        if handle is None:
            return {}
        with self._lock:
            return handle.stop()

    async def stop(self) -> dict[str, Any]:
        return await asyncio.to_thread(self.stop_blocking)

    def _beat_loop(self) -> None:
        self.heartbeat_realtime = _raise_thread_priority()
        while not self._stop.wait(HEARTBEAT_PERIOD_S):
            handle = self.handle
            if handle is None:
                return
            if not handle.alive:
                reason = handle.exit_reason()
                self.last_error = f"engine process ended: {reason}"
                log.error(self.last_error)
                if self.on_death is not None:
                    self.on_death(self.last_error)
                self._restart()
                return
            handle.beat()

    def _restart(self) -> None:
        """A dead engine is replaced (motors were left unpowered by the board's watchdog)."""
        old = self.handle
        if old is not None:
            old.kill()
        self.handle = None
        self.restarts += 1
        try:
            self.start_blocking()
        except EngineError as exc:
            self.last_error = f"engine restart failed: {exc}"
            log.error(self.last_error)

    # -- what the routes use ---------------------------------------------------------------
    @property
    def alive(self) -> bool:
        return self.handle is not None and self.handle.alive

    @property
    def channel(self) -> Channel | None:
        return self.handle.channel if self.handle is not None else None

    def command_blocking(
        self, name: str, args: tuple[float, ...] = (), text: str = "", authorised: bool = False
    ) -> CommandOutcome:
        handle = self.handle
        if handle is None or not handle.alive:
            raise EngineError(self.last_error or "the engine is not running")
        with self._lock:
            reply: Reply = handle.command(name, args, text, authorised)
        return CommandOutcome(reply.accepted, reply.reason, state_name(reply.state))

    async def command(
        self, name: str, args: tuple[float, ...] = (), text: str = "", authorised: bool = False
    ) -> CommandOutcome:
        return await asyncio.to_thread(self.command_blocking, name, args, text, authorised)

    def state(self) -> str:
        handle = self.handle
        if handle is None or not handle.alive:
            return "offline"
        return state_name(handle.status().state)

    def status(self) -> dict[str, Any]:
        handle = self.handle
        if handle is None or not handle.alive:
            return {"alive": False, "state": "offline", "error": self.last_error}
        st = handle.status()
        fault = fault_name(st.fault)
        return {
            "alive": True,
            "state": state_name(st.state),
            "fault": fault,
            # What the supervisor saw, in words ("calibration_failed: …"), while one is
            # latched: the status block carries the code only.
            "fault_detail": self.fault_detail() if fault else "",
            "tick": st.tick,
            "t_s": st.t_s,
            "rate_hz": self.cfg.rate_hz,
            "rig": self.cfg.rig,
            "missed_deadlines": st.missed,
            "jitter_max_us": st.jitter_max_us,  # since the engine started
            "sched_fifo": st.sched_fifo,
            "memory_locked": st.memory_locked,
            "restarts": self.restarts,
            "heartbeat_realtime": self.heartbeat_realtime,
            "error": self.last_error,
            # Percentiles over the last 10 s, from the ticks' own lateness in the ring
            # (the engine does not compute them: a histogram scan is too slow for a tick).
            "recent": jitter_figures(
                handle.channel.recent_telemetry(RECENT_TICKS), self.cfg.rate_hz
            ),
        }

    def fault_detail(self) -> str:
        """The latched fault's detail from the engine (empty when none is known)."""
        channel = self.channel
        return "" if channel is None else channel.fault_text()[1]

    def latest(self) -> dict[str, float] | None:
        """The newest telemetry sample by field name (None before the first tick)."""
        channel = self.channel
        if channel is None:
            return None
        row = channel.latest()
        if row is None:
            return None
        out = dict(zip(("seq", *TELEMETRY_FIELDS), row, strict=True))
        return out

    async def wait_for_state(self, wanted: set[str], timeout_s: float) -> str:
        """Poll the status until the engine reaches one of ``wanted`` (or a fault)."""
        deadline = time.monotonic() + timeout_s
        while True:
            state = self.state()
            if state in wanted or state in ("fault", "estop", "offline"):
                return state
            if time.monotonic() > deadline:
                return state
            await asyncio.sleep(0.02)


def _raise_thread_priority() -> bool:
    """Give the calling (heartbeat) thread SCHED_FIFO priority 10, below the engine's 80.

    Under API load the web process has dozens of busy threads; an ordinary heartbeat
    thread then waited > 0.5 s for the CPU and the GIL, and the engine, hearing no beat,
    stopped the patient's session (bench api found it). Woken first, the thread takes the
    GIL at the next switch interval (set to 1 ms by the app). Falls back silently where
    real-time scheduling is not permitted.
    """
    try:
        os.sched_setscheduler(threading.get_native_id(), os.SCHED_FIFO, os.sched_param(10))
    except (OSError, AttributeError):
        return False
    return True


def engine_config(rig: str, port: str | None, rate_hz: float) -> EngineConfig:
    """The app's engine: idle at start, no virtual rider until a session loads one."""
    cpus = os.cpu_count() or 1
    return EngineConfig(
        rig=rig,
        port=port,
        rate_hz=rate_hz,
        cpu=cpus - 1 if cpus > 1 else None,  # the loop gets the last core to itself
        session=SessionSpec(rider=None),
        test_hooks=False,
    )
