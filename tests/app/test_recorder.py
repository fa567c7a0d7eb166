"""The session recorder on a fake ring and a temp SQLite file: counts, gaps, state and fault
events at the right session times, nothing kept while detached, retries after DB errors."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import pytest
from sqlalchemy import event, select
from sqlalchemy.exc import OperationalError
from sqlalchemy.orm import Session, sessionmaker

from app.db.models import SessionEvent, TelemetryChunk, TrainingSession
from app.services.recorder import SessionRecorder, mark_interrupted
from app.telemetry_codec import decode_chunk
from engine.codes import FAULT_CODES, STATE_CODES
from engine.live.channel import Channel
from tests.app.telemetry_rows import T0_S, FakeRing, add_session, make_db, row

READY, RUNNING, FAULT = STATE_CODES["ready"], STATE_CODES["running"], STATE_CODES["fault"]
TORQUE = FAULT_CODES["torque_limit"]


class ListBus:
    def __init__(self) -> None:
        self.events: list[dict[str, Any]] = []

    def publish(self, event: dict[str, Any]) -> None:
        self.events.append(event)


@pytest.fixture
def db(tmp_path: Path) -> sessionmaker[Session]:
    return make_db(tmp_path)


def chunks(db: sessionmaker[Session], sid: int) -> list[TelemetryChunk]:
    with db() as s:
        q = select(TelemetryChunk).where(TelemetryChunk.session_id == sid)
        return list(s.scalars(q.order_by(TelemetryChunk.seq_first)))


def events(db: sessionmaker[Session], sid: int, kind: str | None = None) -> list[SessionEvent]:
    with db() as s:
        q = select(SessionEvent).where(SessionEvent.session_id == sid)
        if kind is not None:
            q = q.where(SessionEvent.kind == kind)
        return list(s.scalars(q.order_by(SessionEvent.id)))


def session(db: sessionmaker[Session], sid: int) -> TrainingSession:
    with db() as s:
        row = s.get(TrainingSession, sid)
        assert row is not None
        return row


def test_counts_chunks_and_engine_t0(db: sessionmaker[Session]) -> None:
    ring, sid = FakeRing(), add_session(db)
    rec = SessionRecorder(ring, db)
    rec.attach(sid)
    ring.feed(range(500, 510))
    assert rec.flush()
    row = session(db, sid)
    assert (row.samples, row.lost_samples, row.engine_t0_s) == (10, 0, T0_S + 0.5)
    [chunk] = chunks(db, sid)
    assert (chunk.seq_first, chunk.seq_last, chunk.count) == (500, 509, 10)
    assert chunk.t_first_s == 0.0
    assert chunk.t_last_s == pytest.approx(0.009, abs=1e-12)  # session-relative
    assert list(decode_chunk(chunk.data)[:, 0]) == list(range(500, 510))
    assert rec.latest_sample() is not None and rec.latest_sample()[0] == 509  # type: ignore[index]
    ring.feed(range(510, 520))
    counts = rec.detach()
    assert counts == {"session_id": sid, "samples": 20, "lost_samples": 0, "pending_samples": 0}
    assert session(db, sid).samples == 20
    assert session(db, sid).engine_t0_s == T0_S + 0.5  # set once, at the first sample


def test_gap_counts_lost_samples_with_an_event(db: sessionmaker[Session]) -> None:
    ring, sid = FakeRing(), add_session(db)
    rec = SessionRecorder(ring, db)
    rec.attach(sid)
    ring.feed(range(5))
    rec.flush()
    ring.feed([8, 9])  # 5, 6, 7 were overwritten in the ring
    ring.feed([10, 12])  # and 11, inside one drain
    rec.flush()
    row = session(db, sid)
    assert (row.samples, row.lost_samples) == (9, 4)
    assert [(c.seq_first, c.seq_last) for c in chunks(db, sid)] == [(0, 4), (8, 10), (12, 12)]
    gaps = events(db, sid, "telemetry_gap")
    assert [e.message for e in gaps] == ["3 samples lost (seq 5…7)", "1 sample lost (seq 11…11)"]
    assert gaps[0].t_s == pytest.approx(0.008)  # at the first sample after the gap
    assert gaps[0].data == {"seq": 8, "seq_first": 5, "seq_last": 7, "lost": 3}
    assert gaps[1].t_s == pytest.approx(0.012)


def test_state_and_fault_changes_are_events_at_session_times(db: sessionmaker[Session]) -> None:
    ring, sid = FakeRing(), add_session(db)
    bus = ListBus()
    rec = SessionRecorder(ring, db, bus=bus)
    rec.attach(sid)
    ring.feed(range(0, 5), state=READY)
    ring.feed(range(5, 8), state=RUNNING)
    rec.flush()
    ring.feed(range(8, 10), state=FAULT, fault=TORQUE)  # a change right at a flush boundary
    ring.feed(range(10, 12), state=FAULT, fault=0)
    rec.flush()
    got = [(e.kind, e.message, round(e.t_s or 0.0, 6)) for e in events(db, sid)]
    assert got == [
        ("state", "engine ready", 0.0),
        ("state", "engine ready → running", 0.005),
        ("state", "engine running → fault", 0.008),
        ("fault", "fault: torque_limit", 0.008),
        ("fault", "fault cleared: torque_limit", 0.010),
    ]
    fault_event = events(db, sid, "fault")[0]
    assert fault_event.data == {
        "seq": 8,
        "from": "none",
        "to": "torque_limit",
        "code": TORQUE,
    }
    assert [(e["kind"], e["session_id"]) for e in bus.events][:2] == [
        ("state", sid),
        ("state", sid),
    ]
    assert bus.events[3]["message"] == "fault: torque_limit"
    assert bus.events[3]["type"] == "event"
    assert json.loads(json.dumps(bus.events[3]))["data"]["to"] == "torque_limit"


def test_nothing_recorded_while_detached(db: sessionmaker[Session]) -> None:
    ring, sid = FakeRing(), add_session(db)
    rec = SessionRecorder(ring, db)
    ring.feed(range(100))
    assert rec.flush()
    ring.feed(range(100, 110))  # still in the ring when the session attaches: not its data
    rec.attach(sid)
    assert rec.discarded_samples == 110
    ring.feed(range(110, 115))
    assert rec.detach() == {
        "session_id": sid,
        "samples": 5,
        "lost_samples": 0,
        "pending_samples": 0,
    }
    ring.feed(range(115, 130))
    rec.flush()
    assert [(c.seq_first, c.seq_last) for c in chunks(db, sid)] == [(110, 114)]
    assert session(db, sid).samples == 5
    assert session(db, sid).engine_t0_s == T0_S + 0.110
    assert rec.detach() is None


def test_attach_refuses_unknown_or_second_session(db: sessionmaker[Session]) -> None:
    rec = SessionRecorder(FakeRing(), db)
    with pytest.raises(ValueError, match="no session 99"):
        rec.attach(99)
    a, b = add_session(db), add_session(db)
    rec.attach(a)
    rec.attach(a)  # again: no-op
    with pytest.raises(ValueError, match=f"already recording session {a}"):
        rec.attach(b)


def test_reattach_never_rewrites_recorded_seqs(db: sessionmaker[Session]) -> None:
    ring, sid = FakeRing(), add_session(db)
    rec = SessionRecorder(ring, db)
    rec.attach(sid)
    ring.feed(range(10))
    rec.detach()
    rec.attach(sid)
    ring.feed(range(5, 15))  # e.g. a restarted engine counting again: 5…9 are stored
    rec.detach()
    assert [(c.seq_first, c.seq_last) for c in chunks(db, sid)] == [(0, 9), (10, 14)]
    assert session(db, sid).samples == 15
    assert "seq went back" in events(db, sid, "telemetry_gap")[0].message


def test_db_error_is_retried_without_losing_samples(db: sessionmaker[Session]) -> None:
    ring, sid = FakeRing(), add_session(db)
    rec = SessionRecorder(ring, db)
    rec.attach(sid)
    broken = {"on": True}

    def fail(_conn: Any, _cur: Any, statement: str, *_args: Any) -> None:
        if broken["on"] and statement.startswith("INSERT INTO telemetry_chunks"):
            raise OperationalError(statement, None, Exception("disk I/O error"))

    event.listen(db.kw["bind"], "before_cursor_execute", fail)
    ring.feed(range(5), state=READY)
    assert not rec.flush()
    assert rec.failed_flushes == 1
    assert rec.pending_samples == 5
    row = session(db, sid)
    assert (row.samples, row.engine_t0_s) == (0, None)  # the counters rolled back too
    broken["on"] = False
    ring.feed(range(5, 10), state=RUNNING)
    assert rec.flush()
    assert rec.pending_samples == 0
    assert [(c.seq_first, c.seq_last) for c in chunks(db, sid)] == [(0, 4), (5, 9)]
    row = session(db, sid)
    assert (row.samples, row.lost_samples, row.engine_t0_s) == (10, 0, T0_S)
    assert [e.message for e in events(db, sid)] == ["engine ready", "engine ready → running"]


def test_buffer_bound_drops_the_oldest_as_lost(db: sessionmaker[Session]) -> None:
    ring, sid = FakeRing(), add_session(db)
    rec = SessionRecorder(ring, db, max_buffer_samples=6)
    rec.attach(sid)
    broken = {"on": True}

    def fail(_conn: Any, _cur: Any, statement: str, *_args: Any) -> None:
        if broken["on"] and statement.startswith("INSERT"):
            raise OperationalError(statement, None, Exception("database is locked"))

    event.listen(db.kw["bind"], "before_cursor_execute", fail)
    ring.feed(range(5))
    rec.flush()
    ring.feed(range(5, 10))
    rec.flush()  # 10 held > 6: the first 5 go
    assert rec.pending_samples == 5
    broken["on"] = False
    counts = rec.detach()
    assert counts == {"session_id": sid, "samples": 5, "lost_samples": 5, "pending_samples": 0}
    row = session(db, sid)
    assert (row.samples, row.lost_samples) == (5, 5)
    assert [(c.seq_first, c.seq_last) for c in chunks(db, sid)] == [(5, 9)]
    [gap] = events(db, sid, "telemetry_gap")
    assert gap.message == "5 samples dropped: the database was unavailable"
    assert gap.t_s == 0.0


def test_thread_flushes_and_stop_writes_the_rest(db: sessionmaker[Session]) -> None:
    ring, sid = FakeRing(), add_session(db)
    rec = SessionRecorder(lambda: ring, db, flush_s=0.01)  # a provider, as the app passes
    rec.attach(sid)
    rec.start()
    ring.feed(range(50))
    deadline = time.monotonic() + 5.0
    while session(db, sid).samples < 50 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert session(db, sid).samples == 50
    ring.feed(range(50, 60))
    assert rec.stop()
    assert session(db, sid).samples == 60


def test_flush_period_is_bounded(db: sessionmaker[Session]) -> None:
    with pytest.raises(ValueError, match="flush_s"):
        SessionRecorder(FakeRing(), db, flush_s=2.0)


def test_mark_interrupted_keeps_the_data(db: sessionmaker[Session]) -> None:
    running, paused, done = add_session(db), add_session(db, "paused"), add_session(db)
    ring = FakeRing()
    rec = SessionRecorder(ring, db)
    rec.attach(running)
    ring.feed(range(1000))
    rec.detach()
    with db() as s:
        row = s.get(TrainingSession, done)
        assert row is not None
        row.state = "completed"
        s.commit()
    assert mark_interrupted(db) == [running, paused]
    assert [session(db, i).state for i in (running, paused, done)] == [
        "interrupted",
        "interrupted",
        "completed",
    ]
    assert session(db, running).samples == 1000
    assert len(chunks(db, running)) == 1
    [ev] = events(db, running, "state")[-1:]
    assert ev.message.startswith("interrupted: the app restarted while the session was running")
    assert ev.t_s == pytest.approx(0.999)  # the last recorded sample
    assert events(db, paused)[0].t_s is None  # nothing recorded
    assert mark_interrupted(db) == []


def test_a_real_channel_overrun_is_a_gap(db: sessionmaker[Session]) -> None:
    channel = Channel.create(slots=64)
    try:
        sid = add_session(db)
        rec = SessionRecorder(channel, db)
        rec.attach(sid)
        for seq in range(10):
            channel.write_telemetry(row(seq)[1:])
        rec.flush()
        for seq in range(10, 110):  # 100 ticks into 64 slots: the reader keeps the last 63
            channel.write_telemetry(row(seq)[1:])
        rec.flush()
        assert channel.lost_samples == 37
        got = session(db, sid)
        assert (got.samples, got.lost_samples) == (73, 37)
        [gap] = events(db, sid, "telemetry_gap")
        assert gap.message == "37 samples lost (seq 10…46)"
    finally:
        channel.close()


def test_goal_reached_once_at_the_first_running_sample_inside_its_radius() -> None:
    import numpy as np

    from app.services.telemetry_batch import SessionTrack
    from app.telemetry_codec import COLUMNS
    from engine.codes import STATE_CODES

    rows = np.zeros((6, len(COLUMNS)))
    rows[:, 0] = np.arange(6)  # seq
    rows[:, COLUMNS.index("t_s")] = 0.001 * np.arange(6)
    rows[:, COLUMNS.index("x_m")] = [7.0, 8.9, 9.2, 9.6, 10.0, 10.4]
    rows[:, COLUMNS.index("state")] = STATE_CODES["running"]
    rows[1, COLUMNS.index("state")] = STATE_CODES["paused"]  # inside, but not running
    track = SessionTrack(1, goals=(("end", 10.0, 0.0, 1.0),))
    events = [e for e in track.take(rows).events if e["kind"] == "goal"]
    # 8.9 m is 1.1 m away; seq 1 (paused) would not count anyway; seq 2 at 9.2 m: 0.8 m.
    assert [(e["message"], e["t_s"]) for e in events] == [("goal 'end' reached", 0.002)]
    more = rows.copy()
    more[:, 0] += 6
    assert not [e for e in track.take(more).events if e["kind"] == "goal"]  # only once
