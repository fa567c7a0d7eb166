"""The web app's side of the real-time engine: start it, beat its heartbeat, send commands.

The engine runs in its own process (:mod:`app.engine_host`); this class wraps one
:class:`~app.engine_host.EngineHandle` for the async app. The command ring has a single
producer (the handle serialises sending, not waiting: an E-STOP never queues behind a
load), and every command runs in a worker thread (it waits for its reply and must not
hold up the event loop). The heartbeat the engine
checks comes from the heartbeat agent, a process of its own (:mod:`app.heartbeat_agent`);
this side writes only a progress beat, from its event loop every 0.1 s. If this process
dies, is stopped, or its event loop makes no progress for the hung timeout, the agent stops
beating and the engine brakes to a controlled stop, never resuming on its own; a process
that is merely busy keeps its session. A watcher thread replaces a dead engine process.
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
from app.heartbeat_agent import describe
from app.services.loop_figures import jitter_figures
from engine.codes import FAULT_CODES, STATE_CODES, TELEMETRY_FIELDS
from engine.live.channel import Channel, Reply

log = logging.getLogger(__name__)

STATE_NAMES = {code: name for name, code in STATE_CODES.items()}
FAULT_NAMES = {code: name for name, code in FAULT_CODES.items()} | {0: ""}
WATCH_PERIOD_S = 0.02
"""How often the watcher thread looks for a dead engine process."""
LOAD_TIMEOUT_S = 30.0
PROGRESS_PERIOD_S = 0.1
"""The event loop's progress beat (the agent's hung timeout is 5 s: 50 beats)."""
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
        self._watcher: threading.Thread | None = None
        self._progress: asyncio.Task[None] | None = None
        self._progress_from_thread = True
        self.on_death = on_death
        self.started_at = 0.0
        self.restarts = 0
        self.last_error = ""

    # -- life cycle ------------------------------------------------------------------------
    def start_blocking(self) -> None:
        """Start the engine; without an event loop (:meth:`start`) the watcher thread also
        writes the progress beat."""
        self.handle = EngineHandle(self.cfg).start()
        self.started_at = time.monotonic()
        self._stop.clear()
        self._watcher = threading.Thread(target=self._watch_loop, name="engine-watch")
        self._watcher.daemon = True
        self._watcher.start()

    async def start(self) -> None:
        """Start the engine; the progress beat comes from this event loop from now on, so
        the session stops if the loop that serves the clinic (and its E-STOP) freezes for
        longer than the hung timeout, but never because a thread was merely busy."""
        self._progress_from_thread = False
        await asyncio.to_thread(self.start_blocking)
        self._progress = asyncio.get_running_loop().create_task(self._progress_loop())

    def stop_blocking(self) -> dict[str, Any]:
        self._stop.set()
        if self._watcher is not None:
            self._watcher.join(2.0)
        handle, self.handle = self.handle, None
        if handle is None:
            return {}
        with self._lock:
            return handle.stop()

    async def stop(self) -> dict[str, Any]:
        if self._progress is not None:
            self._progress.cancel()
            self._progress = None
        return await asyncio.to_thread(self.stop_blocking)

    async def _progress_loop(self) -> None:
        while True:
            handle = self.handle
            if handle is not None:
                handle.beat()
            await asyncio.sleep(PROGRESS_PERIOD_S)

    def _watch_loop(self) -> None:
        while not self._stop.wait(WATCH_PERIOD_S):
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
            if self._progress_from_thread:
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
        # A load is answered once its scenario is built (off the engine's tick): seconds on
        # a busy machine, where every other command is answered within a tick.
        timeout_s = LOAD_TIMEOUT_S if name == "load" else 1.0
        reply: Reply = handle.command(name, args, text, authorised, timeout_s=timeout_s)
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
            "heartbeat": self.heartbeat_status(),
            "error": self.last_error,
            # Percentiles over the last 10 s, from the ticks' own lateness in the ring
            # (the engine does not compute them: a histogram scan is too slow for a tick).
            "recent": jitter_figures(
                handle.channel.recent_telemetry(RECENT_TICKS), self.cfg.rate_hz
            ),
        }

    def heartbeat_status(self) -> dict[str, Any]:
        """The heartbeat agent's health: alive, its reason for not beating, beat ages."""
        handle = self.handle
        if handle is None:
            return {}
        now = time.monotonic_ns()
        beat_n, beat_ns = handle.channel.app_heartbeat()
        prog_n, prog_ns = handle.channel.progress()
        code, seconds = handle.channel.agent_reason()
        agent = handle.agent
        return {
            "agent_alive": agent is not None and agent.is_alive(),
            "beat_age_s": round((now - beat_ns) * 1e-9, 3) if beat_n else None,
            "progress_age_s": round((now - prog_ns) * 1e-9, 3) if prog_n else None,
            "hung_timeout_s": self.cfg.hung_timeout_s,
            "not_beating_because": describe(code, seconds),
        }

    def fault_detail(self) -> str:
        """The latched fault's detail from the engine (empty when none is known); for a
        lost heartbeat also why the heartbeat agent stopped beating."""
        channel = self.channel
        if channel is None:
            return ""
        text = channel.fault_text()[1]
        if text.startswith("app_heartbeat_lost"):
            why = describe(*channel.agent_reason())
            if why:
                text = f"{text}: {why}"
        return text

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
