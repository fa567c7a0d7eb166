"""Recording the engine's telemetry into the session's tables, from a thread of its own.

:class:`SessionRecorder` drains the shared telemetry ring every ``flush_s`` — it only ever
reads the ring, so it can never hold up the engine — and, while a session is attached,
writes what it drained in one transaction per flush: the samples as packed chunks, the
session's ``samples``/``lost_samples`` counters (and ``engine_t0_s`` at its first sample),
and events for gaps in ``seq`` and for changes of the engine's state or fault code
(:mod:`app.services.telemetry_batch` works those out). With no session attached the ring
is drained and the samples dropped. A failed write is logged and retried at the next
flush with everything held in memory, up to ``max_buffer_samples``; beyond that the oldest
samples are dropped and counted as lost. :func:`mark_interrupted` is for start-up.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Sequence
from typing import Any, Protocol, TypedDict, cast, runtime_checkable

import numpy as np
from sqlalchemy import CursorResult, func, insert, select, update
from sqlalchemy.orm import Session

from app.db.models import SessionEvent, TelemetryChunk, TrainingSession
from app.services.scenarios import built
from app.services.telemetry_batch import SessionTrack, TelemetryBatch
from app.telemetry_codec import N_COLUMNS

log = logging.getLogger(__name__)


@runtime_checkable
class TelemetrySource(Protocol):
    """What the recorder reads: :class:`engine.live.channel.Channel` is one."""

    lost_samples: int

    def drain_telemetry(self) -> Sequence[tuple[float, ...]]: ...


SourceProvider = Callable[[], TelemetrySource | None]
"""The current source, or None (the engine host replaces the channel when it restarts)."""


class EventPublisher(Protocol):
    """Where events go live: :class:`app.services.events.EventBus` is one."""

    def publish(self, event: dict[str, Any]) -> None: ...


class RecordingCounts(TypedDict):
    """What one attachment recorded (JSON-ready: it goes into the session's summary)."""

    session_id: int
    samples: int
    lost_samples: int
    pending_samples: int
    """Held in memory only: the database failed at detach (retried at every flush)."""


class SessionRecorder:
    """Drains a telemetry source into the attached session; safe to call from any thread.

    ``source`` is the ring itself or a function returning the current one. Samples drained
    while a session is attached belong to it; ``attach`` drops what the ring held before.
    """

    def __init__(
        self,
        source: TelemetrySource | SourceProvider,
        session_factory: Callable[[], Session],
        bus: EventPublisher | None = None,
        flush_s: float = 0.25,
        max_buffer_samples: int = 300_000,
    ) -> None:
        if not 0.0 < flush_s <= 1.0:
            raise ValueError(f"flush_s = {flush_s:g} is out of range: allowed (0, 1] s")
        self._source = source
        self._factory = session_factory
        self._bus = bus
        self.flush_s = flush_s
        self.max_buffer_samples = max_buffer_samples
        self._lock = threading.Lock()  # the track, pending batches, the source's read tail
        self._write_lock = threading.Lock()  # one transaction at a time, in drain order
        self._track: SessionTrack | None = None
        self._pending: list[TelemetryBatch] = []
        self._latest: tuple[float, ...] | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.failed_flushes = 0
        self.discarded_samples = 0
        """Drained while no session was attached."""

    # -- life cycle ------------------------------------------------------------------
    def start(self) -> None:
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="telemetry-recorder", daemon=True)
        self._thread.start()

    def stop(self) -> bool:
        """Stop the thread, then a last flush (a session stays attached); True if all saved."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        return self.flush()

    def _run(self) -> None:
        while not self._stop.wait(self.flush_s):
            try:
                self.flush()
            except Exception:  # a bug must not end the recording thread
                log.exception("telemetry recorder: flush failed")

    # -- sessions --------------------------------------------------------------------
    def attach(self, session_id: int) -> None:
        """Record into ``session_id`` from now on (ValueError: unknown, or another is on)."""
        with self._factory() as db:
            row = db.get(TrainingSession, session_id)
            if row is None:
                raise ValueError(f"no session {session_id} to record into")
            t0 = row.engine_t0_s
            goals = _goals_of(row)
            floor = db.scalar(
                select(func.max(TelemetryChunk.seq_last)).where(
                    TelemetryChunk.session_id == session_id
                )
            )
        with self._lock:
            if self._track is not None:
                if self._track.session_id == session_id:
                    return
                raise ValueError(f"already recording session {self._track.session_id}")
            self._collect()  # what the ring holds predates the session: dropped
            self._track = SessionTrack(
                session_id, t0, -1 if floor is None else int(floor), goals=goals
            )

    def detach(self) -> RecordingCounts | None:
        """Record the last samples and stop; this attachment's counts (None: none attached)."""
        with self._write_lock:
            with self._lock:
                self._collect()
                track, self._track = self._track, None
                batches, self._pending = self._pending, []
            self._write(batches)
        if track is None:
            return None
        with self._lock:
            pending = sum(b.samples for b in self._pending if b.session_id == track.session_id)
        return RecordingCounts(
            session_id=track.session_id,
            samples=track.samples,
            lost_samples=track.lost,
            pending_samples=pending,
        )

    @property
    def session_id(self) -> int | None:
        track = self._track
        return None if track is None else track.session_id

    @property
    def pending_samples(self) -> int:
        with self._lock:
            return sum(b.samples for b in self._pending)

    def latest_sample(self) -> tuple[float, ...] | None:
        """The last sample drained, ``(seq, *TELEMETRY_FIELDS)``, attached or not."""
        return self._latest

    # -- one flush -------------------------------------------------------------------
    def flush(self) -> bool:
        """Drain and write now; True when nothing is left waiting for the database."""
        with self._write_lock:
            with self._lock:
                self._collect()
                batches, self._pending = self._pending, []
            return self._write(batches)

    def _drain(self) -> np.ndarray | None:
        source = self._source
        src = source if isinstance(source, TelemetrySource) else source()
        if src is None:
            return None
        rows = src.drain_telemetry()
        if not rows:
            return None
        self._latest = tuple(rows[-1])
        table = np.asarray(rows, dtype=np.float64)
        if table.ndim != 2 or table.shape[1] != N_COLUMNS:
            log.error(
                "telemetry recorder: rows of shape %s, expected n × %d", table.shape, N_COLUMNS
            )
            return None
        return table

    def _collect(self) -> None:
        """Drain into a pending batch for the attached session (caller holds the lock)."""
        rows = self._drain()
        if rows is None:
            return
        if self._track is None:
            self.discarded_samples += len(rows)
            return
        self._pending.append(self._track.take(rows))
        self._shed()

    def _shed(self) -> None:
        """Over the bound (the database keeps failing): the oldest samples go, counted lost."""
        excess = sum(b.samples for b in self._pending) - self.max_buffer_samples
        for batch in self._pending:
            if excess <= 0:
                break
            dropped = batch.drop_samples("the database was unavailable")
            excess -= dropped
            track = self._track
            if track is not None and track.session_id == batch.session_id:
                track.samples -= dropped
                track.lost += dropped

    def _write(self, batches: list[TelemetryBatch]) -> bool:
        """One transaction for all; on failure they go back in front of the queue."""
        if not batches:
            return True
        try:
            with self._factory() as db, db.begin():
                for b in batches:
                    self._write_batch(db, b)
        except Exception as exc:
            self.failed_flushes += 1
            n = self.failed_flushes
            if n & (n - 1) == 0:  # the 1st, 2nd, 4th, 8th … failure: a log, not a flood
                log.error("telemetry recorder: write failed (%d so far), will retry: %s", n, exc)
            with self._lock:
                self._pending = batches + self._pending
                self._shed()
            return False
        if self._bus is not None:
            for b in batches:
                for ev in b.events:  # JSON-ready: the live WebSocket sends them as they are
                    self._bus.publish({"type": "event", **ev, "at": ev["at"].isoformat()})
        with self._lock:
            return not self._pending

    @staticmethod
    def _write_batch(db: Session, b: TelemetryBatch) -> None:
        values: dict[str, Any] = {
            "samples": TrainingSession.samples + b.samples,
            "lost_samples": TrainingSession.lost_samples + b.lost,
        }
        if b.engine_t0_s is not None:
            values["engine_t0_s"] = func.coalesce(TrainingSession.engine_t0_s, b.engine_t0_s)
        stmt = update(TrainingSession).where(TrainingSession.id == b.session_id).values(values)
        if not cast(CursorResult[Any], db.execute(stmt)).rowcount:
            # Deleted while recording: retrying could never succeed.
            log.error(
                "telemetry recorder: session %d is gone, %d samples dropped",
                b.session_id,
                b.samples,
            )
            return
        if b.chunks:
            db.execute(insert(TelemetryChunk), b.chunks)
        if b.events:
            db.execute(insert(SessionEvent), b.events)


def _goals_of(row: TrainingSession) -> tuple[tuple[str, float, float, float], ...]:
    """The session's goals for goal events; none if its scenario cannot be built (it could
    not have been run either, and recording must go on)."""
    try:
        scenario = built(row.scenario)
    except (ValueError, OSError) as exc:
        log.warning("session %s: no goal events, its scenario does not build: %s", row.id, exc)
        return ()
    return tuple((g.name, g.x_m, g.y_m, g.radius_m) for g in scenario.goals)


def mark_interrupted(session_factory: Callable[[], Session]) -> list[int]:
    """At start-up: sessions left running or paused (the app died) become "interrupted".

    Their telemetry and events are kept; each gets a ``state`` event at its last recorded
    time. Returns their ids.
    """
    with session_factory() as db, db.begin():
        rows = db.scalars(
            select(TrainingSession)
            .where(TrainingSession.state.in_(("running", "paused")))
            .order_by(TrainingSession.id)
        ).all()
        for row in rows:
            last_t_s = db.scalar(
                select(func.max(TelemetryChunk.t_last_s)).where(TelemetryChunk.session_id == row.id)
            )
            db.add(
                SessionEvent(
                    session_id=row.id,
                    t_s=last_t_s,
                    kind="state",
                    message=f"interrupted: the app restarted while the session was {row.state}"
                    " (its recorded data is kept)",
                    data={"from": row.state, "to": "interrupted"},
                )
            )
            row.state = "interrupted"
        return [row.id for row in rows]
