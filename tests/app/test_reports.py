"""Reports end to end on a recorded session whose pushes are known by hand.

The session: 30 s at 1 kHz, running throughout, the chair going straight east at 1 m/s
(x = t) on flat tile, both rollers at exactly the virtual wheel speed; the left hand
pushes a 100 N half-sine of 0.4 s every 1.5 s from t = 1 s (19 pushes), the right an
80 N one every 2 s (14 pushes). Rim power = force × 1 m/s, so every push peaks far above
the 20 W threshold and the figures follow by hand.
"""

from __future__ import annotations

import csv
import datetime as dt
import io
import json
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient
from sqlalchemy.orm import Session, sessionmaker

from app.bench_telemetry import record_synthetic_session
from app.cli.main import main
from app.db import migrate
from app.db.engine import make_engine, make_session_factory
from app.db.models import Patient, Scenario, TrainingSession
from app.reports.load import load_reduced
from app.reports.trends import patient_trends
from engine.codes import TELEMETRY_FIELDS
from tests.app.conftest import Login, MakeUser

COL = {name: i for i, name in enumerate(("seq", *TELEMETRY_FIELDS))}
T0_S = 50.0
LEFT = [1.0 + 1.5 * k for k in range(19)]
RIGHT = [1.0 + 2.0 * k for k in range(14)]


def _half_sines(t: np.ndarray, starts: list[float], peak_n: float) -> np.ndarray:
    force = np.zeros_like(t)
    for s in starts:
        inside = (t >= s) & (t <= s + 0.4)
        force[inside] = peak_n * np.sin(math.pi * (t[inside] - s) / 0.4)
    return force


def synthetic_rows(seconds: float = 30.0) -> np.ndarray:
    n = round(seconds * 1000)
    t = np.arange(n) / 1000.0
    rows = np.zeros((n, len(COL)))
    rows[:, COL["seq"]] = np.arange(n)
    rows[:, COL["t_s"]] = T0_S + t
    rows[:, COL["x_m"]] = t
    for name in ("speed_left_mps", "speed_right_mps", "target_left_mps", "target_right_mps"):
        rows[:, COL[name]] = 1.0
    rows[:, COL["force_left_n"]] = _half_sines(t, LEFT, 100.0)
    rows[:, COL["force_right_n"]] = _half_sines(t, RIGHT, 80.0)
    rows[:, COL["state"]] = 3.0
    return rows


def _record(factory: sessionmaker[Session], state: str = "completed", day: int = 1) -> int:
    sid = record_synthetic_session(
        factory, synthetic_rows(), scenario_name="flat_corridor"
    ).session_id
    with factory() as db:
        row = db.get(TrainingSession, sid)
        assert row is not None
        row.state = state
        row.started_at = dt.datetime(2026, 12, day, 9, 0, tzinfo=dt.UTC)
        db.commit()
    return sid


@pytest.fixture
def session_id(db_factory: sessionmaker[Session]) -> int:
    return _record(db_factory)


@pytest.fixture
def signed_in(client: TestClient, make_user: MakeUser, login: Login) -> TestClient:
    make_user("observer", "olga")
    login(client, "olga")
    return client


def test_load_reduces_to_200_hz_block_means(
    db_factory: sessionmaker[Session], session_id: int
) -> None:
    red = load_reduced(db_factory, session_id)
    assert (red.rate_hz, red.source_rate_hz, red.source_samples) == (200.0, 1000.0, 30_000)
    assert len(red) == 6000
    # Block k holds t = 5k … 5k+4 ms: its mean time is 5k + 2 ms, its mean x the same.
    assert red.columns["t_s"][:3] == pytest.approx([0.002, 0.007, 0.012])
    assert red.columns["x_m"][:3] == pytest.approx([0.002, 0.007, 0.012], abs=1e-7)
    assert np.all(red.columns["running"] == 1.0)


def test_a_block_with_one_paused_sample_is_not_running(db_factory: sessionmaker[Session]) -> None:
    rows = synthetic_rows(1.0)
    rows[7, COL["state"]] = 4.0  # paused, in block 1 (samples 5…9)
    rows[12, COL["fault"]] = 13.0
    sid = record_synthetic_session(db_factory, rows, scenario_name="flat_corridor").session_id
    red = load_reduced(db_factory, sid)
    assert list(red.columns["running"][:4]) == [1.0, 0.0, 1.0, 1.0]
    assert list(red.columns["fault"][:4]) == [0.0, 0.0, 13.0, 0.0]


def test_blocks_split_across_pages_are_summed_back(
    db_factory: sessionmaker[Session], monkeypatch: pytest.MonkeyPatch
) -> None:
    rows = synthetic_rows(3.0)
    rows[:, COL["t_s"]] = T0_S + rows[:, COL["seq"]] / 600.0  # a 600 Hz loop: blocks of 3
    sid = record_synthetic_session(db_factory, rows, scenario_name="flat_corridor").session_id
    whole = load_reduced(db_factory, sid)
    monkeypatch.setattr("app.reports.load.PAGE_CHUNKS", 1)  # a page per 250-sample chunk
    paged = load_reduced(db_factory, sid)
    assert (whole.rate_hz, len(whole)) == (200.0, 1000)
    for name, values in whole.columns.items():
        assert np.array_equal(paged.columns[name], values), name


def test_pushes_endpoint_counts_and_times_by_hand(signed_in: TestClient, session_id: int) -> None:
    reply = signed_in.get(f"/api/sessions/{session_id}/pushes")
    assert reply.status_code == 200, reply.text
    doc = reply.json()
    fig = doc["figures"]
    assert (fig["left"]["push_count"], fig["right"]["push_count"]) == (19, 14)
    assert fig["left"]["mean_cycle_time_s"] == pytest.approx(1.5, abs=0.005)
    assert fig["right"]["mean_cycle_time_s"] == pytest.approx(2.0, abs=0.005)
    assert fig["running_s"] == pytest.approx(30.0)
    assert fig["distance_m"] == pytest.approx(30.0, abs=0.01)
    assert fig["mean_speed_mps"] == pytest.approx(1.0, abs=1e-3)
    assert fig["fidelity_rms_pct"] == pytest.approx(0.0, abs=1e-9)
    # Peak forces 100 N and 80 N (15 Hz filter, 200 Hz samples: within 2 %)
    assert fig["left"]["mean_peak_force_n"] == pytest.approx(100.0, rel=0.02)
    assert fig["right"]["mean_peak_force_n"] == pytest.approx(80.0, rel=0.02)
    assert fig["symmetry"]["push_count_pct"] == pytest.approx(100 * 5 / 16.5)
    # Work of a 0.4 s half-sine at 1 m/s: 2·F·T/π = 25.5 J (left), 20.4 J (right)
    left = [p for p in doc["pushes"] if p["side"] == "left"]
    assert [round(p["start_s"], 1) for p in left] == [round(s, 1) for s in LEFT]
    assert np.mean([p["work_j"] for p in left]) == pytest.approx(2 * 100 * 0.4 / math.pi, rel=0.02)
    assert doc["analysis"]["push_parameters"]["power_threshold_w"] == 20.0
    assert doc["analysis"]["analysis_rate_hz"] == 200.0
    assert [(s["slope"], s["surface"]) for s in doc["segments"]] == [("level", "tile")]
    (kind,) = doc["segment_classes"]
    assert (kind["slope"], kind["segments"]) == ("level", 1)
    assert kind["duration_s"] == pytest.approx(30.0)


def test_a_higher_threshold_finds_fewer_pushes(signed_in: TestClient, session_id: int) -> None:
    # The right hand peaks at 80 W: a 90 W threshold leaves only the left's 100 W pushes.
    doc = signed_in.get(f"/api/sessions/{session_id}/pushes?power_threshold_w=90").json()
    assert (doc["figures"]["left"]["push_count"], doc["figures"]["right"]["push_count"]) == (19, 0)
    assert doc["figures"]["symmetry"]["push_count_pct"] == pytest.approx(200.0)


def test_pushes_csv_and_its_sidecar(signed_in: TestClient, session_id: int) -> None:
    reply = signed_in.get(f"/api/sessions/{session_id}/report.csv")
    assert reply.status_code == 200 and reply.headers["content-type"].startswith("text/csv")
    assert f"session-{session_id}-pushes.csv" in reply.headers["content-disposition"]
    rows = list(csv.DictReader(io.StringIO(reply.text)))
    assert len(rows) == 33
    assert list(rows[0])[:4] == ["side", "number", "start_s", "end_s"]
    lasts = [r for r in rows if r["recovery_time_s"] == ""]
    assert sorted((r["side"], r["number"]) for r in lasts) == [("left", "19"), ("right", "14")]
    meta = signed_in.get(f"/api/sessions/{session_id}/report.json").json()
    units = {c["name"]: c["unit"] for c in meta["columns"]}
    assert units["peak_force_n"] == "N" and units["work_j"] == "J" and units["smoothness"] == ""
    assert units["cycle_time_s"] == "s" and units["mean_power_w"] == "W"
    assert meta["rows"] == 33 and meta["table"] == "pushes"
    assert meta["software"]["name"] == "wheelsim" and meta["software"]["version"]
    assert meta["analysis"]["push_parameters"]["onset_power_w"] == 5.0
    assert meta["patient"]["identifier"] == "BENCH"
    assert any(e["kind"] == "state" for e in meta["events"])


def test_segments_and_telemetry_tables(signed_in: TestClient, session_id: int) -> None:
    seg = signed_in.get(f"/api/sessions/{session_id}/report.csv?table=segments")
    (row,) = list(csv.DictReader(io.StringIO(seg.text)))
    assert (row["slope"], row["surface"]) == ("level", "tile")
    assert float(row["duration_s"]) == pytest.approx(30.0)
    tele = signed_in.get(f"/api/sessions/{session_id}/report.csv?table=telemetry")
    lines = tele.text.splitlines()
    assert len(lines) == 1 + 30_000 and lines[0].split(",")[:2] == ["seq", "t_s"]
    meta = signed_in.get(f"/api/sessions/{session_id}/report.json?table=telemetry").json()
    units = {c["name"]: c["unit"] for c in meta["columns"]}
    assert units["speed_left_mps"] == "m/s" and units["motor_left_nm"] == "N·m"
    assert units["lateness_us"] == "µs" and units["state"] == ""
    assert meta["rows"] == 30_000 and meta["sample_rate_hz"] == 1000.0


def test_report_pdf(signed_in: TestClient, session_id: int) -> None:
    reply = signed_in.get(f"/api/sessions/{session_id}/report.pdf")
    assert reply.status_code == 200
    assert reply.headers["content-type"] == "application/pdf"
    assert reply.content.startswith(b"%PDF-") and reply.content.rstrip().endswith(b"%%EOF")


def test_refusals(
    signed_in: TestClient,
    make_client: Callable[..., TestClient],
    db_factory: sessionmaker[Session],
    session_id: int,
) -> None:
    assert signed_in.get("/api/sessions/999/pushes").status_code == 404
    assert signed_in.get("/api/sessions/999/report.csv?table=telemetry").status_code == 404
    assert signed_in.get("/api/patients/999/trends").status_code == 404
    bad = signed_in.get(f"/api/sessions/{session_id}/pushes?power_threshold_w=3")  # < onset
    assert bad.status_code == 422 and "power_threshold_w" in bad.text
    assert (
        signed_in.get(f"/api/sessions/{session_id}/pushes?power_threshold_w=nan").status_code == 422
    )
    assert signed_in.get(f"/api/sessions/{session_id}/report.csv?table=x").status_code == 422
    with db_factory() as db:
        empty = TrainingSession(
            patient_id=db.query(Patient).first().id,  # type: ignore[union-attr]
            scenario_id=db.query(Scenario).first().id,  # type: ignore[union-attr]
            scheduled_at=dt.datetime(2026, 12, 20, tzinfo=dt.UTC),
        )
        db.add(empty)
        db.commit()
        empty_id = empty.id
    conflict = signed_in.get(f"/api/sessions/{empty_id}/report.pdf")
    assert conflict.status_code == 409 and "no recorded telemetry" in conflict.json()["detail"]
    anonymous = make_client()
    for path in ("pushes", "report.pdf", "report.csv", "report.json"):
        assert anonymous.get(f"/api/sessions/{session_id}/{path}").status_code == 401
    assert anonymous.get("/api/patients/1/trends").status_code == 401


def test_trends_cache_each_ended_session(
    signed_in: TestClient, db_factory: sessionmaker[Session], session_id: int
) -> None:
    second = _record(db_factory, state="completed", day=8)  # the same patient, a week on
    with db_factory() as db:
        first, other = db.get(TrainingSession, session_id), db.get(TrainingSession, second)
        assert first is not None and other is not None
        assert other.patient_id == first.patient_id
        patient_id = first.patient_id
    doc = signed_in.get(f"/api/patients/{patient_id}/trends").json()
    assert [p["session_id"] for p in doc["points"]] == [session_id, second]  # oldest first
    assert doc["metrics"]["push_frequency_per_min"] == pytest.approx([(38 + 28) / 2] * 2)
    with db_factory() as db:
        row = db.get(TrainingSession, second)
        assert row is not None and row.summary["analysis"]["version"] >= 1
        # A cached figure is what the trend reads: change it and see it come back.
        cached = dict(row.summary["analysis"])
        cached["headline"] = {**cached["headline"], "mean_speed_mps": 9.0}
        row.summary = {**row.summary, "analysis": cached}
        db.commit()
    again = patient_trends(db_factory, patient_id)
    assert [p.mean_speed_mps for p in again.points] == [pytest.approx(1.0, abs=1e-3), 9.0]
    pdf = signed_in.get(f"/api/patients/{patient_id}/trends.pdf")
    assert pdf.status_code == 200 and pdf.content.startswith(b"%PDF-")


def _recorded_database(tmp_path: Path) -> tuple[str, int]:
    """A clinic database file with one recorded session: its URL and the session's id."""
    url = f"sqlite:///{tmp_path / 'clinic.db'}"
    migrate.upgrade(url)
    engine = make_engine(url)
    sid = _record(make_session_factory(engine))
    engine.dispose()
    return url, sid


def test_cli_report_writes_pdf_and_tables(tmp_path: Path) -> None:
    url, sid = _recorded_database(tmp_path)
    out = tmp_path / "r.pdf"
    code = main(
        ["report", str(sid), "--out", str(out), "--csv-dir", str(tmp_path), "--db", url, "--json"]
    )
    assert code == 0
    assert out.read_bytes().startswith(b"%PDF-")
    pushes = (tmp_path / f"session-{sid}-pushes.csv").read_text().splitlines()
    assert len(pushes) == 1 + 33
    meta = json.loads((tmp_path / f"session-{sid}-pushes.csv.json").read_text())
    assert meta["rows"] == 33
    assert not list(tmp_path.glob(".*.part"))
    assert main(["report", "999", "--out", str(out), "--db", url]) == 2
    assert main(["report", str(sid), "--out", str(tmp_path / "r.txt"), "--db", url]) == 2
    assert main(["report", str(sid), "--out", str(out), "--telemetry", "--db", url]) == 2


def test_cli_report_that_cannot_be_written_blames_the_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    url, sid = _recorded_database(tmp_path)
    taken = tmp_path / "taken.pdf"
    (taken / "inside").mkdir(parents=True)  # a directory where the PDF should go
    assert main(["report", str(sid), "--out", str(taken), "--db", url]) == 2
    err = capsys.readouterr().err
    assert err == f"wheelsim report: cannot write {taken}: Is a directory\n"
    assert not list(tmp_path.glob(".*.part"))
