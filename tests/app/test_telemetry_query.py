"""Reading telemetry back: exact samples for a range and a decimation, CSV and JSON by hand.

The recorded session holds seq 0…1999 at 1 kHz (session time t = seq/1000 s), written by
the recorder in flushes of 250 samples; its fields are ``seq + i/4`` (telemetry_rows).
"""

from __future__ import annotations

import json
import math
import threading
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from sqlalchemy.orm import Session, sessionmaker

from app import telemetry_query
from app.services.recorder import SessionRecorder
from app.telemetry_query import (
    EXPORT_COLUMNS,
    TelemetryTable,
    csv_stream,
    iter_telemetry,
    json_stream,
    read_telemetry,
)
from engine.codes import TELEMETRY_FIELDS
from tests.app.telemetry_rows import FakeRing, add_session, make_db

N = 2000


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> tuple[sessionmaker[Session], int]:
    db = make_db(Path(tmp_path_factory.mktemp("query")))
    ring, sid = FakeRing(), add_session(db)
    rec = SessionRecorder(ring, db)
    rec.attach(sid)
    for first in range(0, N, 250):
        ring.feed(range(first, first + 250))
        rec.flush()
    rec.detach()
    return db, sid


def seqs(table: TelemetryTable) -> list[int]:
    return [int(s) for s in table.columns["seq"]]


def test_everything_with_session_relative_times(
    recorded: tuple[sessionmaker[Session], int],
) -> None:
    db, sid = recorded
    table = read_telemetry(db, sid)
    assert len(table) == N
    assert seqs(table) == list(range(N))
    assert list(table.columns) == list(EXPORT_COLUMNS)
    assert table.columns["t_s"][0] == 0.0
    assert table.columns["t_s"][1234] == 1.234  # rounded to the ns: exactly the decimal
    assert table.columns["x_m"][10] == 10.25
    assert table.columns["state"][10] == 3.0


def test_range_is_half_open(recorded: tuple[sessionmaker[Session], int]) -> None:
    db, sid = recorded
    assert seqs(read_telemetry(db, sid, from_s=0.5, to_s=1.0)) == list(range(500, 1000))
    assert seqs(read_telemetry(db, sid, from_s=1.999)) == [1999]  # from only
    assert seqs(read_telemetry(db, sid, from_s=1.9985)) == [1999]
    assert seqs(read_telemetry(db, sid, to_s=0.003)) == [0, 1, 2]  # to only
    assert len(read_telemetry(db, sid, from_s=5.0)) == 0  # past the end
    assert len(read_telemetry(db, sid, from_s=0.7, to_s=0.7)) == 0


def test_decimation_counts_from_the_first_sample_in_range(
    recorded: tuple[sessionmaker[Session], int],
) -> None:
    db, sid = recorded
    got = seqs(read_telemetry(db, sid, from_s=0.5, to_s=1.0, every=3))
    assert got[:3] == [500, 503, 506]
    assert got[-1] == 998
    assert len(got) == 167  # ⌈500 / 3⌉
    assert seqs(read_telemetry(db, sid, every=1000)) == [0, 1000]


def test_pieces_join_up_across_chunk_and_piece_boundaries(
    recorded: tuple[sessionmaker[Session], int], monkeypatch: pytest.MonkeyPatch
) -> None:
    db, sid = recorded
    monkeypatch.setattr(telemetry_query, "PAGE_CHUNKS", 3)  # pages of 750 samples
    pieces = list(iter_telemetry(db, sid, from_s=0.1, every=7, piece_samples=40))
    assert len(pieces) == 3  # one a page: 0.1…0.75 s, 0.75…1.5 s, 1.5…2 s
    joined = [s for p in pieces for s in seqs(p)]
    assert joined == list(range(100, N, 7))


def test_streams_hand_over_errors_and_stop_early(
    recorded: tuple[sessionmaker[Session], int], monkeypatch: pytest.MonkeyPatch
) -> None:
    db, sid = recorded

    def broken() -> Iterator[TelemetryTable]:
        yield from iter_telemetry(db, sid, to_s=0.01)
        raise ValueError("telemetry blob is corrupt")

    with pytest.raises(ValueError, match="corrupt"):
        b"".join(csv_stream(broken()))
    monkeypatch.setattr(telemetry_query, "PAGE_CHUNKS", 1)  # 8 pieces of 250 samples
    stream = csv_stream(iter_telemetry(db, sid, piece_samples=1))
    assert next(stream).startswith(b"seq,t_s,")
    assert next(stream).startswith(b"0,0,")
    assert [t for t in threading.enumerate() if t.name == "telemetry-prefetch"]
    stream.close()  # a client that went away: the prefetch thread ends too
    assert not [t for t in threading.enumerate() if t.name == "telemetry-prefetch"]


def test_bad_queries(recorded: tuple[sessionmaker[Session], int]) -> None:
    db, sid = recorded
    with pytest.raises(LookupError, match="no session 999"):
        read_telemetry(db, 999)
    with pytest.raises(ValueError, match="every"):
        iter_telemetry(db, sid, every=0)
    with pytest.raises(ValueError, match="before from_s"):
        iter_telemetry(db, sid, from_s=2.0, to_s=1.0)
    with pytest.raises(ValueError, match="finite"):
        iter_telemetry(db, sid, from_s=math.nan)


def test_a_session_without_samples_is_empty(recorded: tuple[sessionmaker[Session], int]) -> None:
    db, _ = recorded
    empty = add_session(db)
    table = read_telemetry(db, empty)
    assert len(table) == 0
    assert b"".join(csv_stream(iter_telemetry(db, empty))) == (
        ",".join(EXPORT_COLUMNS).encode() + b"\n"
    )


def test_csv_header_and_a_row_by_hand(recorded: tuple[sessionmaker[Session], int]) -> None:
    db, sid = recorded
    text = b"".join(csv_stream(iter_telemetry(db, sid, from_s=0.005, to_s=0.007))).decode()
    lines = text.splitlines()
    assert lines[0] == (
        "seq,t_s,x_m,y_m,heading_rad,pitch_rad,roll_rad,speed_left_mps,speed_right_mps,"
        "target_left_mps,target_right_mps,motor_left_nm,motor_right_nm,force_left_n,"
        "force_right_n,hand_left_nm,hand_right_nm,state,fault,platform_pitch_rad,"
        "platform_roll_rad,lateness_us,exec_us"
    )
    # seq 5 at 5 ms; the fields 5 + i/4 for i = 1…15, state 3 (running), fault 0, then
    # i = 16…19. Floats print as their shortest float32 form.
    assert lines[1] == (
        "5,0.005,5.25,5.5,5.75,6,6.25,6.5,6.75,7,7.25,7.5,7.75,8,8.25,8.5,8.75,3,0,9,9.25,9.5,9.75"
    )
    assert len(lines) == 3


def test_csv_prints_float32_short_and_non_finite(tmp_path: Path) -> None:
    rows = np.zeros((1, len(EXPORT_COLUMNS)))
    rows[0, EXPORT_COLUMNS.index("x_m")] = 0.1  # stored as float32: prints 0.1 again
    rows[0, EXPORT_COLUMNS.index("pitch_rad")] = math.nan
    rows[0, EXPORT_COLUMNS.index("roll_rad")] = -math.inf
    line = b"".join(csv_stream([TelemetryTable.from_rows(rows)])).decode().splitlines()[1]
    assert line.split(",")[:7] == ["0", "0", "0.1", "0", "0", "nan", "-inf"]


def test_json_rows_match_the_csv(recorded: tuple[sessionmaker[Session], int]) -> None:
    db, sid = recorded
    doc = json.loads(b"".join(json_stream(iter_telemetry(db, sid, to_s=0.5, every=100), sid)))
    assert doc["session_id"] == sid
    assert doc["columns"] == list(EXPORT_COLUMNS)
    assert [r[0] for r in doc["rows"]] == [0, 100, 200, 300, 400]
    row = dict(zip(doc["columns"], doc["rows"][2], strict=True))
    assert row["t_s"] == 0.2
    assert row["x_m"] == 200.25
    assert row["exec_us"] == 204.75
    assert (row["state"], row["fault"]) == (3, 0)
    assert len(TELEMETRY_FIELDS) + 1 == len(doc["rows"][0])


def test_json_has_null_for_non_finite_and_valid_when_empty() -> None:
    rows = np.zeros((2, len(EXPORT_COLUMNS)))
    rows[0, EXPORT_COLUMNS.index("x_m")] = math.nan
    rows[1, EXPORT_COLUMNS.index("y_m")] = math.inf
    rows[1, EXPORT_COLUMNS.index("heading_rad")] = -math.inf
    doc = json.loads(b"".join(json_stream([TelemetryTable.from_rows(rows)], 7)))
    assert doc["rows"][0][2] is None
    assert doc["rows"][1][3:5] == [None, None]
    assert json.loads(b"".join(json_stream([], 7))) == {
        "session_id": 7,
        "columns": list(EXPORT_COLUMNS),
        "rows": [],
    }
