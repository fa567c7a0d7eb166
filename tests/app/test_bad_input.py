"""Malformed requests get a 422 naming the field — the cases schemathesis found answered
with a 500 or taken as a value nobody sent (tests/app/test_schemathesis.py runs the search)."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient

from app.schemas.common import MAX_ID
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
TOO_BIG = MAX_ID + 1  # 2**53: past JSON's exact integers


@pytest.fixture
def admin(api_app: FastAPI, make_user: MakeUser, login: Login) -> Iterator[TestClient]:
    make_user("admin", "ada")
    with TestClient(api_app) as client:  # the lifespan syncs the built-in scenarios
        client.headers["X-CSRF-Token"] = login(client, "ada", "correct-horse-battery")
        yield client


def _refused(reply: Any, *loc: str | int) -> None:
    """A 422 whose first error is about the field at ``loc``."""
    assert reply.status_code == 422, (reply.status_code, reply.text)
    assert reply.json()["detail"][0]["loc"] == list(loc), reply.json()


def _session_body(client: TestClient, identifier: str = "MRN-S") -> dict[str, Any]:
    """A valid ``POST /api/sessions`` body for a new patient with one wheelchair."""
    new = {**PATIENT, "identifier": identifier, "wheelchairs": [CHAIR]}
    patient = client.post("/api/patients", json=new).json()
    scenario = client.get("/api/scenarios").json()[0]
    return {
        "patient_id": patient["id"],
        "wheelchair_id": patient["wheelchairs"][0]["id"],
        "scenario_id": scenario["id"],
        "scheduled_at": "2026-12-14T09:00:00Z",
    }


@pytest.mark.parametrize(
    ("method", "path", "name"),
    [
        ("GET", "/api/patients/{}", "patient_id"),
        ("PATCH", "/api/patients/1/wheelchairs/{}", "chair_id"),
        ("GET", "/api/scenarios/{}", "scenario_id"),
        ("GET", "/api/sessions/{}", "session_id"),
        ("GET", "/api/sessions/{}/events", "session_id"),
        ("POST", "/api/sessions/{}/start", "session_id"),
        ("GET", "/api/users/{}", "user_id"),
        ("DELETE", "/api/auth/tokens/{}", "token_id"),
        ("GET", "/api/sessions/{}/telemetry", "session_id"),
    ],
)
def test_an_id_past_the_range_is_a_422_not_a_500(
    admin: TestClient, method: str, path: str, name: str
) -> None:
    body = {} if method == "PATCH" else None
    for too_big in (2**63, TOO_BIG):  # 2**63 was an OverflowError in sqlite3: a 500
        _refused(admin.request(method, path.format(too_big), json=body), "path", name)
    unknown = admin.request(method, path.format(MAX_ID), json=body)  # in range: not found
    assert unknown.status_code == 404, unknown.text


def test_offsets_and_body_ids_past_the_range_are_422s(admin: TestClient) -> None:
    _refused(admin.get("/api/patients", params={"offset": 2**63}), "query", "offset")
    _refused(admin.get("/api/sessions", params={"offset": TOO_BIG}), "query", "offset")
    body = _session_body(admin)
    too_big = {**body, "scenario_id": 2**63}
    _refused(admin.post("/api/sessions", json=too_big), "body", "scenario_id")


def test_a_boolean_is_not_a_number(admin: TestClient) -> None:
    chair = {**CHAIR, "com_offset_m": False}  # pydantic's lax mode read it as 0.0 m
    reply = admin.post("/api/patients", json={**PATIENT, "wheelchairs": [chair]})
    _refused(reply, "body", "wheelchairs", 0, "com_offset_m")
    body = _session_body(admin)
    _refused(admin.post("/api/sessions", json={**body, "seed": True}), "body", "seed")
    _refused(admin.post("/api/sessions", json={**body, "patient_id": True}), "body", "patient_id")
    _refused(admin.patch("/api/users/1", json={"active": 0}), "body", "active")
    hand = {"left_nm": 1.0, "right_nm": False}
    _refused(admin.post("/api/rig/hand", json=hand), "body", "right_nm")


def test_an_integral_float_is_an_integer(admin: TestClient) -> None:
    body = _session_body(admin)
    made = admin.post("/api/sessions", json={**body, "patient_id": float(body["patient_id"])})
    assert made.status_code == 201, made.text
    assert made.json()["patient_id"] == body["patient_id"]
    _refused(admin.post("/api/sessions", json={**body, "seed": 1.5}), "body", "seed")


def test_dates_and_times_are_iso_text_not_numbers(admin: TestClient) -> None:
    # pydantic read a number as a Unix timestamp: 0.5 was 1970-01-01T00:00:00.5Z.
    reply = admin.post("/api/patients", json={**PATIENT, "birth_date": 0})
    _refused(reply, "body", "birth_date")
    body = _session_body(admin)
    _refused(
        admin.post("/api/sessions", json={**body, "scheduled_at": 0.5}), "body", "scheduled_at"
    )
    listed = admin.get("/api/sessions", params={"scheduled_to": "0.5"})
    _refused(listed, "query", "scheduled_to")
    naive = admin.get("/api/sessions", params={"scheduled_from": "2026-12-14T00:00:00"})
    _refused(naive, "query", "scheduled_from")  # was a 422 whose detail named no field
    week = {"scheduled_from": "2026-12-14T00:00:00Z", "scheduled_to": "2026-12-15T00:00:00+01:00"}
    assert admin.get("/api/sessions", params=week).status_code == 200


def test_patch_null_is_refused_by_the_field_unless_it_may_be_empty(admin: TestClient) -> None:
    patient = admin.post("/api/patients", json={**PATIENT, "wheelchairs": [CHAIR]}).json()
    pid, cid = patient["id"], patient["wheelchairs"][0]["id"]
    _refused(admin.patch(f"/api/patients/{pid}", json={"identifier": None}), "body", "identifier")
    chair_url = f"/api/patients/{pid}/wheelchairs/{cid}"
    _refused(admin.patch(chair_url, json={"name": None}), "body", "name")
    cleared = admin.patch(f"/api/patients/{pid}", json={"birth_date": None})
    assert cleared.status_code == 200 and cleared.json()["birth_date"] is None
    estimated = admin.patch(chair_url, json={"yaw_inertia_kgm2": None})
    assert estimated.status_code == 200 and estimated.json()["yaw_inertia_kgm2"] is None
    body = _session_body(admin)
    sid = admin.post("/api/sessions", json=body).json()["id"]
    _refused(admin.patch(f"/api/sessions/{sid}", json={"scenario_id": None}), "body", "scenario_id")
    engine_defaults = admin.patch(f"/api/sessions/{sid}", json={"wheelchair_id": None})
    assert engine_defaults.status_code == 200 and engine_defaults.json()["wheelchair_id"] is None


def test_the_schema_lists_the_riders_and_documents_the_refusals(api_app: FastAPI) -> None:
    spec = api_app.openapi()
    rider = spec["components"]["schemas"]["SessionCreate"]["properties"]["rider"]
    assert "steady" in rider["anyOf"][0]["enum"]
    read = spec["paths"]["/api/patients/{patient_id}"]["get"]["responses"]
    assert {"200", "401", "404", "422"} <= set(read)
    start = spec["paths"]["/api/sessions/{session_id}/start"]["post"]["responses"]
    assert {"200", "401", "403", "404", "409", "503"} <= set(start)
