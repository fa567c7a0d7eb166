"""A whole session end to end: the real app (lifespan, engine process, recorder) on the sim
rig with a virtual rider, driven through the HTTP API and watched on the live WebSocket."""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from app.db.engine import make_engine, make_session_factory
from app.db.migrate import upgrade
from app.db.models import User
from app.security.passwords import hash_password
from app.settings import Settings
from app.web import create_app

PASSWORD = "correct horse battery"


def _add_user(url: str, name: str, role: str) -> None:
    factory = make_session_factory(make_engine(url))
    with factory() as db:
        db.add(User(username=name, role=role, password_hash=hash_password(PASSWORD)))
        db.commit()


def _login(client: TestClient, name: str) -> dict[str, str]:
    r = client.post("/api/auth/login", json={"username": name, "password": PASSWORD})
    assert r.status_code == 200, r.text
    return {"X-CSRF-Token": r.json()["csrf_token"]}


def _wait(client: TestClient, want: str, timeout_s: float) -> dict[str, Any]:
    deadline = time.monotonic() + timeout_s
    while True:
        engine = client.get("/api/health").json()["engine"]
        if engine["state"] == want or time.monotonic() > deadline:
            return dict(engine)
        time.sleep(0.05)


@pytest.fixture
def live_app(tmp_path: Path) -> Iterator[tuple[TestClient, str]]:
    url = f"sqlite:///{tmp_path / 'clinic.db'}"
    upgrade(url)
    _add_user(url, "clara", "clinician")
    _add_user(url, "otto", "observer")
    settings = Settings(data_dir=tmp_path, db_url=url, rig="sim", viewer=False)
    with TestClient(create_app(settings)) as client:
        yield client, url


def test_virtual_rider_session_end_to_end(live_app: tuple[TestClient, str]) -> None:
    client, _url = live_app
    csrf = _login(client, "clara")
    patient = client.post(
        "/api/patients",
        headers=csrf,
        json={
            "identifier": "MRN-1",
            "full_name": "Test Patient",
            "body_mass_kg": 70.0,
            "wheelchairs": [
                {
                    "name": "rigid",
                    "chair_mass_kg": 12.0,
                    "wheel_radius_m": 0.305,
                    "rim_radius_m": 0.27,
                    "track_width_m": 0.56,
                    "com_offset_m": 0.12,
                }
            ],
        },
    )
    assert patient.status_code == 201, patient.text
    p = patient.json()
    scenarios = {s["name"]: s for s in client.get("/api/scenarios").json()}
    assert {"flat_corridor", "mixed_course", "ramp_1in12"} <= set(scenarios)
    created = client.post(
        "/api/sessions",
        headers=csrf,
        json={
            "patient_id": p["id"],
            "wheelchair_id": p["wheelchairs"][0]["id"],
            "scenario_id": scenarios["flat_corridor"]["id"],
            "scheduled_at": "2026-12-14T09:00:00Z",
            "rider": "steady",
        },
    )
    assert created.status_code == 201, created.text
    sid = created.json()["id"]

    started = client.post(f"/api/sessions/{sid}/start", headers=csrf)
    assert started.status_code == 200, started.text
    assert started.json()["session"]["state"] == "running"
    # A second start while it runs is a conflict.
    assert client.post(f"/api/sessions/{sid}/start", headers=csrf).status_code == 409

    engine = _wait(client, "running", 60.0)  # homing = roller calibration first
    assert engine["state"] == "running", engine

    # The live stream: decimated state at ~50 Hz with the chair moving forward.
    with client.websocket_connect("/api/live") as ws:
        states = []
        t_end = time.monotonic() + 2.0
        while time.monotonic() < t_end:
            msg = ws.receive_json()
            if msg["type"] == "state":
                states.append(msg)
    assert len(states) >= 50, f"{len(states)} state messages in 2 s"
    assert all(s["engine_state"] == "running" for s in states)
    assert states[-1]["x_m"] > states[0]["x_m"], "the virtual chair did not move"

    # Keyboard hands on the sim rig: bounded torque and hold, else a 422 naming the field.
    push = client.post("/api/rig/hand", headers=csrf, json={"left_nm": 10, "right_nm": 10})
    assert push.status_code == 200, push.text
    hard = client.post("/api/rig/hand", headers=csrf, json={"left_nm": 100, "right_nm": 0})
    assert hard.status_code == 422 and hard.json()["detail"][0]["loc"] == ["body", "left_nm"]

    # E-stop: the engine latches it; clear it (a clinician confirms), then stop.
    r = client.post("/api/estop", headers=csrf)
    assert r.status_code == 200 and r.json()["engine_state"] == "estop", r.text
    deadline = time.monotonic() + 10.0
    while True:
        cleared = client.post("/api/faults/clear", headers=csrf)
        if cleared.status_code == 200 or time.monotonic() > deadline:
            break
        time.sleep(0.2)
    assert cleared.status_code == 200, cleared.text
    assert cleared.json()["engine_state"] == "idle"
    stopped = client.post(f"/api/sessions/{sid}/stop", headers=csrf)
    assert stopped.status_code == 200, stopped.text
    final = client.get(f"/api/sessions/{sid}").json()
    assert final["state"] == "completed"
    assert final["samples"] > 1000 and final["lost_samples"] == 0, final
    kinds = [e["kind"] for e in client.get(f"/api/sessions/{sid}/events").json()]
    assert "estop" in kinds and "state" in kinds and "control" in kinds, kinds

    # Every tick was stored: the CSV has one line a sample, consecutive sequence numbers.
    csv = client.get(f"/api/sessions/{sid}/telemetry", params={"format": "csv"})
    assert csv.status_code == 200 and csv.headers["content-type"].startswith("text/csv")
    lines = csv.text.strip().split("\n")
    header = lines[0].split(",")
    assert header[:2] == ["seq", "t_s"] and "speed_left_mps" in header
    seqs = [int(line.split(",", 1)[0]) for line in lines[1:]]
    assert len(seqs) == final["samples"]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))
    # Decimated JSON over the first second: every 10th sample of 1 kHz → 100 rows.
    js = client.get(
        f"/api/sessions/{sid}/telemetry", params={"from": 0, "to": 1.0, "every": 10}
    ).json()
    assert js["columns"] == header and len(js["rows"]) == 100, len(js["rows"])
    t_col = header.index("t_s")
    assert js["rows"][1][t_col] - js["rows"][0][t_col] == pytest.approx(0.010, abs=1e-6)


def test_observer_reads_but_cannot_move_the_rig(live_app: tuple[TestClient, str]) -> None:
    client, _url = live_app
    csrf = _login(client, "otto")
    assert client.get("/api/sessions").status_code == 200
    for path in ("/api/sessions/1/start", "/api/sessions/1/stop", "/api/faults/clear"):
        r = client.post(path, headers=csrf)
        assert r.status_code == 403, (path, r.status_code, r.text)
    # The e-stop is open to every signed-in user (stopping never moves the rig).
    assert client.post("/api/estop", headers=csrf).status_code == 200
