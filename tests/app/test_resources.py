"""Route tests for patients, wheelchairs, scenarios and sessions, by role (no rig: the
control routes answer 503 here; tests/app/test_session_e2e.py runs them on the sim rig)."""

from __future__ import annotations

import re
from collections.abc import Iterator
from typing import Any

import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient
from starlette.testclient import WebSocketDenialResponse
from starlette.websockets import WebSocketDisconnect

from tests.app.conftest import Login, MakeUser

CHAIR = {
    "name": "rigid",
    "chair_mass_kg": 12.0,
    "wheel_radius_m": 0.305,
    "rim_radius_m": 0.27,
    "track_width_m": 0.56,
    "com_offset_m": 0.12,
}
PATIENT = {"identifier": "MRN-7", "full_name": "Ada Example", "body_mass_kg": 68.0}
OPEN = {("POST", "/api/auth/login"), ("POST", "/api/auth/logout"), ("GET", "/api/health")}
"""Open on purpose: logging out without a login is a harmless no-op (idempotent)."""


@pytest.fixture
def app_client(api_app: FastAPI) -> Iterator[TestClient]:
    with TestClient(api_app) as client:  # runs the lifespan: built-in scenarios synced
        yield client


@pytest.fixture
def staff(app_client: TestClient, make_user: MakeUser, login: Login) -> dict[str, str]:
    make_user("clinician", "clara")
    return {"X-CSRF-Token": login(app_client, "clara", "correct-horse-battery")}


def _patient(client: TestClient, csrf: dict[str, str], **extra: Any) -> dict[str, Any]:
    r = client.post("/api/patients", headers=csrf, json={**PATIENT, **extra})
    assert r.status_code == 201, r.text
    return dict(r.json())


def _scenario_id(client: TestClient, name: str = "flat_corridor") -> int:
    rows = client.get("/api/scenarios").json()
    return int(next(s["id"] for s in rows if s["name"] == name))


def test_every_route_but_login_and_health_needs_a_login(api_app: FastAPI) -> None:
    checked = 0
    with TestClient(api_app) as client:
        for path, ops in api_app.openapi()["paths"].items():
            for method in ops:
                if (method.upper(), path) in OPEN:
                    continue
                concrete = re.sub(r"\{[a-z_]+\}", "1", path)
                r = client.request(method.upper(), concrete, json={})
                assert r.status_code == 401, (method, concrete, r.status_code, r.text)
                checked += 1
        with client.websocket_connect("/api/live") as ws:  # the live stream too
            with pytest.raises(WebSocketDisconnect) as closed:
                ws.receive_json()
            assert closed.value.code == 4401
    assert checked >= 25, checked


def test_patient_crud_search_and_wheelchairs(app_client: TestClient, staff: dict[str, str]) -> None:
    p = _patient(app_client, staff, wheelchairs=[CHAIR])
    assert p["wheelchairs"][0]["yaw_inertia_kgm2"] is None  # estimated at session start
    _patient(app_client, staff, identifier="MRN-8", full_name="Bo Other")
    found = app_client.get("/api/patients", params={"q": "ada"}).json()
    assert [x["identifier"] for x in found] == ["MRN-7"]
    dup = app_client.post("/api/patients", headers=staff, json=PATIENT)
    assert dup.status_code == 409 and "MRN-7" in dup.json()["detail"]
    r = app_client.patch(f"/api/patients/{p['id']}", headers=staff, json={"body_mass_kg": 70.5})
    assert r.status_code == 200 and r.json()["body_mass_kg"] == 70.5
    chair = app_client.post(
        f"/api/patients/{p['id']}/wheelchairs", headers=staff, json={**CHAIR, "name": "sport"}
    )
    assert chair.status_code == 201
    assert len(app_client.get(f"/api/patients/{p['id']}/wheelchairs").json()) == 2
    assert app_client.get("/api/patients/999").status_code == 404
    gone = app_client.delete(f"/api/patients/{p['id']}", headers=staff)
    assert gone.status_code == 204
    assert app_client.get(f"/api/patients/{p['id']}").status_code == 404


def test_bad_patient_input_names_the_field(app_client: TestClient, staff: dict[str, str]) -> None:
    r = app_client.post("/api/patients", headers=staff, json={**PATIENT, "body_mass_kg": -3})
    assert r.status_code == 422
    assert r.json()["detail"][0]["loc"] == ["body", "body_mass_kg"]
    r = app_client.post(
        "/api/patients",
        headers=staff,
        json={**PATIENT, "wheelchairs": [{**CHAIR, "wheel_radius_m": "big"}]},
    )
    assert r.status_code == 422 and "wheel_radius_m" in r.json()["detail"][0]["loc"]


def test_scenarios_builtin_readonly_and_upload_validated(
    app_client: TestClient, staff: dict[str, str]
) -> None:
    rows = app_client.get("/api/scenarios").json()
    ramp = next(s for s in rows if s["name"] == "ramp_1in12")
    # 1:12 is 8.33 %: the route's largest grade, as built and smoothed.
    assert ramp["builtin"] and 8.2 < ramp["max_grade_pct"] < 8.4
    assert app_client.delete(f"/api/scenarios/{ramp['id']}", headers=staff).status_code == 409
    doc = {
        "format_version": 1,
        "title": "Short ramp",
        "terrain": {
            "kind": "track",
            "width_m": 2.0,
            "segments": [
                {"length_m": 3.0, "grade_pct": 0},
                {"length_m": 4.0, "grade_pct": 5.0},
            ],
        },
    }
    made = app_client.post("/api/scenarios", headers=staff, json={"name": "short", "document": doc})
    assert made.status_code == 201, made.text
    assert made.json()["length_m"] == pytest.approx(7.0, abs=0.3)
    steep = {**doc, "terrain": {**doc["terrain"], "segments": [{"length_m": 4, "grade_pct": 25}]}}
    r = app_client.post("/api/scenarios", headers=staff, json={"name": "steep", "document": steep})
    assert r.status_code == 422 and "platform shows at most 16.7 %" in r.json()["detail"][0]["msg"]
    bad = {**doc, "terrain": {**doc["terrain"], "width_m": -1}}
    r = app_client.post("/api/scenarios", headers=staff, json={"name": "bad", "document": bad})
    assert r.status_code == 422
    assert r.json()["detail"][0]["loc"][:3] == ["body", "document", "terrain"], r.json()


def test_session_scheduling_and_state_rules(app_client: TestClient, staff: dict[str, str]) -> None:
    p = _patient(app_client, staff, wheelchairs=[CHAIR])
    body = {
        "patient_id": p["id"],
        "scenario_id": _scenario_id(app_client),
        "scheduled_at": "2026-12-14T09:00:00Z",
        "rider": "steady",
    }
    r = app_client.post("/api/sessions", headers=staff, json=body)
    assert r.status_code == 201 and r.json()["state"] == "scheduled", r.text
    sid = r.json()["id"]
    later = {**body, "scheduled_at": "2026-12-20T09:00:00Z"}
    assert app_client.post("/api/sessions", headers=staff, json=later).status_code == 201
    week = app_client.get(
        "/api/sessions",
        params={"scheduled_from": "2026-12-14T00:00:00Z", "scheduled_to": "2026-12-15T00:00:00Z"},
    ).json()
    assert [s["id"] for s in week] == [sid]
    bad_rider = app_client.post("/api/sessions", headers=staff, json={**body, "rider": "nobody"})
    assert bad_rider.status_code == 422 and "unknown virtual rider" in bad_rider.text
    naive = app_client.post(
        "/api/sessions", headers=staff, json={**body, "scheduled_at": "2026-12-14T09:00:00"}
    )
    assert naive.status_code == 422
    missing = app_client.post("/api/sessions", headers=staff, json={**body, "patient_id": 99})
    assert missing.status_code == 404
    ok = app_client.patch(f"/api/sessions/{sid}", headers=staff, json={"notes": "bring gloves"})
    assert ok.status_code == 200 and ok.json()["notes"] == "bring gloves"
    # No engine in this app: control answers 503, and nothing changes.
    start = app_client.post(f"/api/sessions/{sid}/start", headers=staff)
    assert start.status_code == 503
    assert app_client.get(f"/api/sessions/{sid}").json()["state"] == "scheduled"
    # A patient with sessions keeps their records.
    assert app_client.delete(f"/api/patients/{p['id']}", headers=staff).status_code == 409


def test_observer_reads_but_never_writes(
    app_client: TestClient, staff: dict[str, str], make_user: MakeUser, login: Login
) -> None:
    p = _patient(app_client, staff)
    make_user("observer", "otto")
    other = TestClient(app_client.app)
    csrf = {"X-CSRF-Token": login(other, "otto", "correct-horse-battery")}
    assert other.get(f"/api/patients/{p['id']}").status_code == 200
    writes = [
        ("POST", "/api/patients", {**PATIENT, "identifier": "X1"}),
        ("PATCH", f"/api/patients/{p['id']}", {"notes": "x"}),
        ("DELETE", f"/api/patients/{p['id']}", None),
        ("POST", f"/api/patients/{p['id']}/wheelchairs", CHAIR),
        ("POST", "/api/scenarios", {"name": "x", "document": {}}),
        ("POST", "/api/sessions", {}),
        ("POST", "/api/sessions/1/start", None),
        ("POST", "/api/sessions/1/pause", None),
        ("POST", "/api/sessions/1/resume", None),
        ("POST", "/api/sessions/1/stop", None),
        ("POST", "/api/faults/clear", None),
    ]
    for method, url, body in writes:
        r = other.request(method, url, headers=csrf, json=body)
        # 403 even for an invalid body: the role is checked before the body.
        assert r.status_code == 403, (method, url, r.status_code)


def test_every_change_is_audited(app_client: TestClient, staff: dict[str, str]) -> None:
    from sqlalchemy import select

    from app.db.models import AuditEntry

    p = _patient(app_client, staff)
    app_client.patch(f"/api/patients/{p['id']}", headers=staff, json={"notes": "n"})
    factory = app_client.app.state.services.session_factory  # type: ignore[attr-defined]
    with factory() as db:
        actions = [(a.username, a.action, a.target_id) for a in db.scalars(select(AuditEntry))]
    assert ("clara", "patient.create", str(p["id"])) in actions
    assert ("clara", "patient.update", str(p["id"])) in actions


def test_a_birth_date_in_the_future_or_before_1900_is_refused(
    app_client: TestClient, staff: dict[str, str]
) -> None:
    import datetime as dt

    soon = (dt.datetime.now(dt.UTC) + dt.timedelta(days=2)).date().isoformat()
    for bad, why in ((soon, "is in the future"), ("1899-12-31", "is before 1900-01-01")):
        r = app_client.post("/api/patients", headers=staff, json={**PATIENT, "birth_date": bad})
        assert r.status_code == 422, r.text
        (err,) = r.json()["detail"]
        assert err["loc"] == ["body", "birth_date"] and why in err["msg"]
    today = dt.datetime.now(dt.UTC).date().isoformat()
    p = _patient(app_client, staff, birth_date=today)
    r = app_client.patch(f"/api/patients/{p['id']}", headers=staff, json={"birth_date": soon})
    assert r.status_code == 422 and "is in the future" in r.json()["detail"][0]["msg"]


def test_patient_search_wildcards_are_plain_characters(
    app_client: TestClient, staff: dict[str, str]
) -> None:
    _patient(app_client, staff)  # MRN-7, Ada …
    _patient(app_client, staff, identifier="MRN_8", full_name="Cy Hundred")
    _patient(app_client, staff, identifier="MRN/9", full_name="Di 100% Sure")

    def ids(q: str) -> list[str]:
        reply = app_client.get("/api/patients", params={"q": q})
        assert reply.status_code == 200, reply.text
        return sorted(x["identifier"] for x in reply.json())

    assert ids("%") == ["MRN/9"]  # not everyone
    assert ids("_") == ["MRN_8"]
    assert ids("mrn_") == ["MRN_8"]  # the underscore is not "any one character"
    assert ids("mrn") == ["MRN-7", "MRN/9", "MRN_8"]
    assert ids("/") == ["MRN/9"]  # the escape character is itself too
    assert ids("0%") == ["MRN/9"]
    bad = app_client.get("/api/patients", params={"q": "a\x00"})
    assert bad.status_code == 422
    assert bad.json()["detail"][0]["loc"] == ["query", "q"]  # FastAPI's own 422 shape


def test_live_stream_closes_when_its_login_ends(
    app_client: TestClient, staff: dict[str, str]
) -> None:
    with app_client.websocket_connect("/api/live") as ws:
        assert app_client.post("/api/auth/logout", headers=staff).status_code == 204
        with pytest.raises(WebSocketDisconnect) as closed:
            while True:  # no engine here: nothing arrives until the re-check closes it
                ws.receive_json()
        assert closed.value.code == 4401


def test_live_stream_refuses_another_origin_even_signed_in(
    app_client: TestClient, staff: dict[str, str]
) -> None:
    evil = {"Origin": "http://evil.example"}
    with (
        pytest.raises(WebSocketDenialResponse) as denied,
        app_client.websocket_connect("/api/live", headers=evil),
    ):
        pass
    assert denied.value.status_code == 403
    assert denied.value.json() == {"detail": "cross-origin WebSocket refused"}
    own = {"Origin": "http://testserver"}  # the page's own origin: accepted
    with app_client.websocket_connect("/api/live", headers=own) as ws:
        assert app_client.post("/api/auth/logout", headers=staff).status_code == 204
        with pytest.raises(WebSocketDisconnect) as closed:
            while True:
                ws.receive_json()
        assert closed.value.code == 4401


def test_estop_has_no_grace_after_an_explicit_sign_out(
    app_client: TestClient, staff: dict[str, str]
) -> None:
    cookie = app_client.cookies.get("wheelsim_session")
    assert cookie and app_client.post("/api/estop", headers=staff).status_code == 503  # no rig
    assert app_client.post("/api/auth/logout", headers=staff).status_code == 204
    # A copy of the cookie, with the login's own CSRF token, no longer presses it.
    app_client.cookies.set("wheelsim_session", cookie)
    assert app_client.post("/api/estop", headers=staff).status_code == 401


def test_estop_still_works_from_a_login_the_idle_logoff_ended(
    app_client: TestClient, staff: dict[str, str]
) -> None:
    import datetime as dt

    from sqlalchemy import update

    from app.db.models import LoginSession

    factory = app_client.app.state.services.session_factory  # type: ignore[attr-defined]
    with factory() as db:
        an_hour_ago = dt.datetime.now(dt.UTC) - dt.timedelta(hours=1)
        db.execute(update(LoginSession).values(last_seen_at=an_hour_ago))
        db.commit()
    assert app_client.get("/api/me").status_code == 401  # idle: signed off (and ended)
    assert app_client.post("/api/patients", headers=staff, json=PATIENT).status_code == 401
    # The E-STOP still gets through (to the engine: none here, so 503, not 401) …
    assert app_client.post("/api/estop", headers=staff).status_code == 503
    # … but only with the login's own CSRF token: no other site can press it.
    assert app_client.post("/api/estop").status_code == 401
    assert app_client.post("/api/estop", headers={"X-CSRF-Token": "x" * 43}).status_code == 401
