"""Running a clinic session on the engine: start, pause, resume, stop, e-stop, clear.

The clinic's session states (scheduled → running ⇄ paused → completed | aborted |
interrupted) sit above the engine's (idle → homing → ready → running ⇄ paused → finished,
fault, e-stop). Starting a session loads it into the engine (scenario, the patient's
wheelchair as parameter overrides, the virtual rider) and arms it; the engine homes and
calibrates the rollers, and a watcher task starts the run once the engine reports
``ready``. A fault or an e-stop keeps the clinic session open: after a clinician clears the
fault, ``resume`` re-arms (re-calibrates) and runs on, or ``stop`` ends it as aborted.
Only one session runs at a time (one rig); a second start is a conflict.
"""

from __future__ import annotations

import asyncio
import contextlib
import datetime as dt
import json
import logging
import os
import tempfile
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.db.models import SessionEvent, TrainingSession, User, utcnow
from app.reports.trends import session_headline
from app.schemas.patient import DEFAULT_YAW_INERTIA_PER_KG
from app.services.audit import audit
from app.services.scenarios import engine_reference

log = logging.getLogger(__name__)

READY_TIMEOUT_S = 120.0
ACTIVE = ("running", "paused")


@dataclass
class ControlError(Exception):
    """A control action refused: ``status`` is the HTTP status to answer with."""

    status: int
    message: str

    def __str__(self) -> str:
        return self.message


def session_overrides(row: TrainingSession) -> dict[str, str]:
    """The patient's wheelchair as engine parameters (``wheelsim params`` names)."""
    out = {"control.mode": row.mode, "control.controller": row.controller}
    chair = row.wheelchair
    mass = row.patient.body_mass_kg + (chair.chair_mass_kg if chair is not None else 15.0)
    out["chair.mass_kg"] = repr(mass)
    if chair is not None:
        inertia = chair.yaw_inertia_kgm2 or DEFAULT_YAW_INERTIA_PER_KG * mass
        out |= {
            "chair.yaw_inertia_kgm2": repr(inertia),
            "chair.wheel_radius_m": repr(chair.wheel_radius_m),
            "chair.track_width_m": repr(chair.track_width_m),
            "chair.com_offset_m": repr(chair.com_offset_m),
        }
    else:
        out["chair.yaw_inertia_kgm2"] = repr(DEFAULT_YAW_INERTIA_PER_KG * mass)
    return out


class SessionController:
    def __init__(self, services: Any) -> None:
        self.services = services
        self._handoff = Path(tempfile.mkdtemp(prefix="wheelsim-"))
        """Session files for the engine's ``load`` (its path must fit a 96-byte slot)."""
        self._watchers: dict[int, asyncio.Task[None]] = {}
        self._lock = asyncio.Lock()
        self._analysis = ThreadPoolExecutor(1, thread_name_prefix="session-analysis")
        """Analyses each ended session once, in the background, so that a patient's trend
        reads cached figures instead of decoding every session on its first request."""

    # -- helpers -----------------------------------------------------------------------
    @property
    def engine(self) -> Any:
        engine = self.services.engine
        if engine is None or not engine.alive:
            raise ControlError(503, "the engine is not running (rig none, or it failed)")
        return engine

    def _event(
        self, db: Session, row: TrainingSession | None, kind: str, message: str, **data: Any
    ) -> None:
        t_s = None
        if row is not None and row.engine_t0_s is not None and self.services.engine is not None:
            latest = self.services.engine.latest()
            if latest is not None:
                t_s = latest["t_s"] - row.engine_t0_s
        db.add(
            SessionEvent(
                session_id=row.id if row else None, t_s=t_s, kind=kind, message=message, data=data
            )
        )
        bus = self.services.bus
        if bus is not None:
            bus.publish(
                {
                    "type": "event",
                    "session_id": row.id if row else None,
                    "kind": kind,
                    "message": message,
                    "t_s": t_s,
                }
            )

    def active(self, db: Session) -> TrainingSession | None:
        return db.scalar(select(TrainingSession).where(TrainingSession.state.in_(ACTIVE)))

    def _write_session_file(self, row: TrainingSession) -> str:
        doc = {
            "scenario": engine_reference(row.scenario, self.services.settings.data_dir),
            "rider": row.rider,
            "overrides": session_overrides(row),
            "seed": row.seed,
        }
        path = self._handoff / f"{row.id}.json"
        path.write_text(json.dumps(doc), encoding="utf-8")
        text = str(path)
        if len(text.encode()) > 95:
            raise ControlError(500, f"session hand-off path too long for the engine: {text}")
        return text

    async def _to_idle(self, engine: Any) -> str:
        """Bring a finished or ready engine back to idle so a session can load."""
        state = engine.state()
        if state == "finished":
            reply = await engine.command("reset")
        elif state in ("ready", "homing"):
            reply = await engine.command("stop")
        else:
            return str(state)
        if not reply.accepted:
            return str(engine.state())
        # The status block lags a command's reply by up to 10 ticks: reading it at once
        # still said "finished", and the first start after a session was always refused.
        return str(await engine.wait_for_state({"idle"}, 1.0))

    # -- actions -----------------------------------------------------------------------
    async def start(self, db: Session, row: TrainingSession, user: User, request: Any) -> str:
        async with self._lock:
            engine = self.engine
            other = self.active(db)
            if other is not None and other.id != row.id:
                raise ControlError(409, f"session {other.id} is {other.state}: stop it first")
            if row.state != "scheduled":
                raise ControlError(
                    409, f"session {row.id} is {row.state}; only a scheduled one starts"
                )
            state = await self._to_idle(engine)
            if state in ("fault", "estop"):
                raise ControlError(409, f"the rig is in {state}: clear it first")
            if state != "idle":
                raise ControlError(409, f"the engine is {state}, not idle")
            path = self._write_session_file(row)
            loaded = await engine.command("load", text=path)
            if not loaded.accepted:
                # The stored session, not this request, is what the engine refused.
                raise ControlError(409, f"session {row.id} does not load: {loaded.reason}")
            armed = await engine.command("arm")
            if not armed.accepted:
                raise ControlError(409, armed.reason)
            self.services.recorder.attach(row.id)
            row.state = "running"
            row.started_at = utcnow()
            audit(db, user, "session.start", "session", row.id, request=request)
            self._event(db, row, "control", f"started by {user.username}", user=user.username)
            db.commit()
            self._watch(row.id)
            return str(armed.state)

    def _watch(self, session_id: int) -> None:
        old = self._watchers.pop(session_id, None)
        if old is not None:
            old.cancel()
        task = asyncio.create_task(self._run_when_ready(session_id))
        self._watchers[session_id] = task
        task.add_done_callback(lambda _t: self._watchers.pop(session_id, None))

    async def _run_when_ready(self, session_id: int) -> None:
        """Homing and calibration take seconds: start the run when the engine is ready,
        then stop it when the planned duration has passed."""
        engine = self.services.engine
        # The status block lags the command reply by up to 10 ticks: first see the arm
        # take effect (homing), so a stale "idle" is not read as a failed calibration.
        await engine.wait_for_state({"homing", "ready"}, 2.0)
        state = await engine.wait_for_state({"ready", "idle"}, READY_TIMEOUT_S)
        with self.services.session_factory() as db:
            row = db.get(TrainingSession, session_id)
            if row is None or row.state not in ACTIVE:
                return
            if state != "ready":
                detail = engine.fault_detail() if state == "fault" else ""
                why = f" ({detail})" if detail else ""
                self._event(db, row, "fault", f"the rig did not become ready: engine {state}{why}")
                db.commit()
                return
            outcome = await engine.command("start")
            self._event(db, row, "state", f"running ({outcome.reason})")
            db.commit()
            duration = row.planned_duration_s
            started = row.started_at
        if duration is None or started is None:
            return
        # The planned duration counts from the start call, across a re-arm after a fault:
        # a resumed session ends when it was planned to, not a whole duration later.
        elapsed = (utcnow() - started).total_seconds()
        await asyncio.sleep(max(0.0, duration - elapsed))
        with self.services.session_factory() as db:
            row = db.get(TrainingSession, session_id)
            if row is not None and row.state in ACTIVE:
                await self._finish(db, row, None, "completed", "planned duration reached", None)

    async def pause(self, db: Session, row: TrainingSession, user: User, request: Any) -> str:
        if row.state != "running":
            raise ControlError(409, f"session {row.id} is {row.state}; only a running one pauses")
        outcome = await self.engine.command("pause")
        if not outcome.accepted:
            raise ControlError(409, outcome.reason)
        row.state = "paused"
        audit(db, user, "session.pause", "session", row.id, request=request)
        self._event(db, row, "control", f"paused by {user.username}", user=user.username)
        db.commit()
        return str(outcome.state)

    async def resume(self, db: Session, row: TrainingSession, user: User, request: Any) -> str:
        if row.state not in ACTIVE:
            raise ControlError(409, f"session {row.id} is {row.state}; nothing to resume")
        engine = self.engine
        state = engine.state()
        if state == "paused":
            outcome = await engine.command("resume")
        elif state == "idle":
            # After a cleared fault: re-arm (home and re-calibrate), then run on.
            outcome = await engine.command("arm")
            if outcome.accepted:
                self._watch(row.id)
        else:
            raise ControlError(
                409, f"the engine is {state}: resume needs paused (or idle after a fault)"
            )
        if not outcome.accepted:
            raise ControlError(409, outcome.reason)
        row.state = "running"
        audit(db, user, "session.resume", "session", row.id, request=request)
        self._event(db, row, "control", f"resumed by {user.username}", user=user.username)
        db.commit()
        return str(outcome.state)

    async def stop(
        self, db: Session, row: TrainingSession, user: User, request: Any, outcome: str
    ) -> str:
        if row.state not in ACTIVE:
            raise ControlError(409, f"session {row.id} is {row.state}; nothing to stop")
        return await self._finish(db, row, user, outcome, f"stopped by {user.username}", request)

    async def _finish(
        self,
        db: Session,
        row: TrainingSession,
        user: User | None,
        outcome: str,
        why: str,
        request: Any,
    ) -> str:
        engine = self.services.engine
        state = "offline"
        if engine is not None and engine.alive:
            state = engine.state()
            if state in ("running", "paused", "homing", "ready"):
                await engine.command("stop")
            if state in ("fault", "estop"):
                outcome = "aborted"
            state = await self._to_idle(engine)
        watcher = self._watchers.pop(row.id, None)
        if watcher is not None and watcher is not asyncio.current_task():
            watcher.cancel()
        counts = await asyncio.to_thread(self.services.recorder.detach)
        db.refresh(row)
        row.state = outcome
        row.ended_at = utcnow()
        row.summary = {**(row.summary or {}), "recorder": counts, "ended_by": why}
        if user is not None:
            audit(db, user, f"session.{outcome}", "session", row.id, request=request)
        self._event(db, row, "state", f"{outcome}: {why}")
        db.commit()
        if row.samples:
            self._analysis.submit(self._analyse, row.id, outcome)
        return str(state)

    def _analyse(self, session_id: int, state: str) -> None:
        try:
            session_headline(self.services.session_factory, session_id, state)
        except Exception:  # a report request will compute it (and show the error) later
            log.exception("session %s: background analysis failed", session_id)

    async def estop(self, db: Session, user: User, request: Any) -> str:
        engine = self.engine
        outcome = await engine.command("estop")
        row = self.active(db)
        audit(db, user, "estop", "rig", "", {"accepted": outcome.accepted}, request=request)
        self._event(db, row, "estop", f"E-STOP by {user.username}", user=user.username)
        db.commit()
        if not outcome.accepted:
            raise ControlError(409, outcome.reason)
        return str(outcome.state)

    async def clear_fault(self, db: Session, user: User, request: Any) -> str:
        engine = self.engine
        outcome = await engine.command("clear_fault", authorised=True)
        row = self.active(db)
        audit(
            db,
            user,
            "fault.clear",
            "rig",
            "",
            {"accepted": outcome.accepted, "reason": outcome.reason},
            request=request,
        )
        if outcome.accepted:
            self._event(db, row, "control", f"fault cleared by {user.username}")
        db.commit()
        if not outcome.accepted:
            raise ControlError(409, outcome.reason)
        return str(outcome.state)

    def engine_died(self, reason: str) -> None:
        """From the heartbeat thread: the running session is interrupted, data kept."""
        with self.services.session_factory() as db:
            row = self.active(db)
            if row is None:
                return
            with contextlib.suppress(Exception):
                self.services.recorder.detach()
            row.state = "interrupted"
            row.ended_at = utcnow()
            self._event(db, row, "fault", f"interrupted: {reason}")
            db.commit()

    async def shutdown(self) -> None:
        """Server stopping: a session still running is interrupted (its data kept)."""
        for task in list(self._watchers.values()):
            task.cancel()
        with self.services.session_factory() as db:
            row = self.active(db)
            if row is not None:
                with contextlib.suppress(Exception):
                    await asyncio.to_thread(self.services.recorder.detach)
                row.state = "interrupted"
                row.ended_at = dt.datetime.now(dt.UTC)
                self._event(db, row, "state", "interrupted: the server stopped")
                db.commit()
        self._analysis.shutdown(wait=True, cancel_futures=True)
        with contextlib.suppress(OSError):
            for p in self._handoff.iterdir():
                p.unlink()
            os.rmdir(self._handoff)
