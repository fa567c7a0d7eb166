"""Schemathesis against the app's own OpenAPI: requests generated from it (valid and
malformed) sent to the real app — lifespan run, built-in scenarios synced, the controller
and the engine process on the sim rig — must never get a 5xx, must get answers the schema
describes (every default check), every 422 must name its field (``detail[*].loc``), and the
admin's token must keep reaching the routes. Bounded: 10 examples per control route and 25
per other operation (plus schemathesis' examples and coverage cases), ~70 s in all.

The sim rig runs for the whole module, control routes included: its engine takes ~5 s to
start, so one lifespan serves every test. Schemathesis' own ASGI transport ends the app's
lifespan after each operation's test (40 operations: over 3 min of engine restarts) and its
fixture-loaded schemas (``schemathesis.pytest.from_fixture``) fail on pytest 9 (``Function``
has no ``_nodeid``). So the schema is ``create_app(...).openapi()`` loaded with
``from_dict`` (the live app's is checked equal to it), and ``case.call`` goes through
:class:`ClientAdapter` to one started ``TestClient``: every request on the event loop the
lifespan runs on, as under uvicorn. Leaving the client's context stops the engine, and the
fixture checks that its process is gone.
"""

from __future__ import annotations

import io
import os
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import requests
import schemathesis
import urllib3
from fastapi import FastAPI
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, settings
from schemathesis.specs.openapi.checks import (
    allow_header_conformance,
    positive_data_acceptance,
)
from sqlalchemy import update
from sqlalchemy.orm import Session, sessionmaker

from app.db.engine import make_engine, make_session_factory
from app.db.migrate import upgrade
from app.db.models import ApiToken, User
from app.security.passwords import hash_password
from app.services.container import Services
from app.settings import Settings
from app.web import create_app

PASSWORD = "correct horse battery"
BASE_URL = "http://testserver"
CHAIR = {
    "name": "rigid",
    "chair_mass_kg": 12.0,
    "wheel_radius_m": 0.305,
    "rim_radius_m": 0.27,
    "track_width_m": 0.56,
    "com_offset_m": 0.12,
}
CONTROL = r"/(start|pause|resume|stop)$|^/api/(estop|faults/clear|rig/hand)$"
"""The routes that move the engine (each start arms it and calibrates the rollers)."""


def _spec() -> dict[str, Any]:
    """The OpenAPI of ``create_app`` (routes only: nothing here touches a database)."""
    data_dir = Path(tempfile.gettempdir())
    spec_settings = Settings(data_dir=data_dir, rig="none", viewer=False)
    services = Services(settings=spec_settings, session_factory=sessionmaker())
    return create_app(spec_settings, services).openapi()


SPEC = _spec()
schema = schemathesis.openapi.from_dict(SPEC)


class ClientAdapter(requests.adapters.HTTPAdapter):
    """A ``requests`` adapter that hands each prepared request to a started ``TestClient``
    and gives back its reply, bytes for bytes (no cookies kept between requests)."""

    def __init__(self, client: TestClient) -> None:
        super().__init__()
        self.client = client

    def send(  # type: ignore[override]
        self, request: requests.PreparedRequest, *args: Any, **kwargs: Any
    ) -> requests.Response:
        reply = self.client.request(
            request.method or "GET",
            request.url or "",
            headers=dict(request.headers),
            content=request.body,
            follow_redirects=False,
        )
        self.client.cookies.clear()
        raw = urllib3.HTTPResponse(
            body=io.BytesIO(reply.content),
            headers=urllib3.HTTPHeaderDict(reply.headers.multi_items()),
            status=reply.status_code,
            reason=reply.reason_phrase,
            version=11,
            preload_content=False,
            decode_content=False,
        )
        return self.build_response(request, raw)


@dataclass(frozen=True)
class Clinic:
    """The running app, a session into it, and the admin credential every request carries."""

    app: FastAPI
    client: TestClient
    """The started client (lifespan running), for hand-written requests."""
    http: requests.Session
    """The same client behind ``requests``, for schemathesis' ``case.call``."""
    factory: sessionmaker[Session]
    admin_id: int
    token_id: int
    headers: dict[str, str]

    def restore_caller(self) -> None:
        """Undo what a generated request may do to the caller itself (revoke its token,
        demote or deactivate the admin), so the requests after it still reach the routes."""
        with self.factory() as db:
            db.execute(
                update(User).where(User.id == self.admin_id).values(active=True, role="admin")
            )
            db.execute(update(ApiToken).where(ApiToken.id == self.token_id).values(revoked=False))
            db.commit()


def _login(client: TestClient, username: str) -> dict[str, str]:
    reply = client.post("/api/auth/login", json={"username": username, "password": PASSWORD})
    assert reply.status_code == 200, reply.text
    return {"X-CSRF-Token": reply.json()["csrf_token"]}


def _seed(client: TestClient) -> None:
    """Patient 1 with wheelchair 1, and session 1 scheduled on a built-in scenario."""
    csrf = _login(client, "clara")
    patient = client.post(
        "/api/patients",
        headers=csrf,
        json={
            "identifier": "MRN-1",
            "full_name": "Test Patient",
            "body_mass_kg": 70.0,
            "wheelchairs": [CHAIR],
        },
    )
    assert patient.status_code == 201, patient.text
    p = patient.json()
    scenarios = client.get("/api/scenarios").json()
    session = client.post(
        "/api/sessions",
        headers=csrf,
        json={
            "patient_id": p["id"],
            "wheelchair_id": p["wheelchairs"][0]["id"],
            "scenario_id": min(s["id"] for s in scenarios),
            "scheduled_at": "2026-12-14T09:00:00Z",
            "rider": "steady",
        },
    )
    assert session.status_code == 201, session.text
    assert (p["id"], p["wheelchairs"][0]["id"], session.json()["id"]) == (1, 1, 1)


@pytest.fixture(scope="module")
def clinic(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Clinic]:
    tmp = tmp_path_factory.mktemp("schemathesis")
    url = f"sqlite:///{tmp / 'clinic.db'}"
    upgrade(url)
    factory = make_session_factory(make_engine(url))
    with factory() as db:
        for name, role in (("ada", "admin"), ("clara", "clinician")):
            db.add(User(username=name, role=role, password_hash=hash_password(PASSWORD)))
        db.commit()
    with pytest.MonkeyPatch.context() as env:
        for name in list(os.environ):
            if name.upper().startswith("WHEELSIM_"):
                env.delenv(name)
        app = create_app(Settings(data_dir=tmp, db_url=url, rig="sim", viewer=False))
    assert app.openapi() == SPEC
    services = app.state.services
    with TestClient(app, base_url=BASE_URL) as client:  # the lifespan: engine, recorder
        assert services.extras.get("controller") is not None
        assert services.engine is not None and services.engine.alive
        engine_process = services.engine.handle.process
        _seed(client)
        csrf = _login(client, "ada")
        made = client.post("/api/auth/tokens", headers=csrf, json={"name": "schemathesis"})
        assert made.status_code == 201, made.text
        client.cookies.clear()  # from here on only the bearer token signs requests in
        http = requests.Session()
        http.mount(BASE_URL, ClientAdapter(client))
        with factory() as db:
            admin_id = db.query(User.id).filter_by(username="ada").scalar()
        yield Clinic(
            app=app,
            client=client,
            http=http,
            factory=factory,
            admin_id=admin_id,
            token_id=made.json()["id"],
            headers={"Authorization": f"Bearer {made.json()['token']}"},
        )
        http.close()
    assert not engine_process.is_alive(), "the engine process outlived the app"


REFUSED_BY_DESIGN = {
    401: {"POST /api/auth/login"},  # a generated user name and password sign no one in
    403: {"POST /api/auth/tokens"},  # tokens are issued to cookie logins, never to a token
}


def the_caller_stays_signed_in(ctx: Any, response: Any, case: Any) -> bool | None:
    """Every request carries a live admin token, so a 401 or 403 elsewhere means the run
    stopped reaching the routes (and would pass every other check on documented 401s)."""
    allowed = REFUSED_BY_DESIGN.get(response.status_code)
    if allowed is not None:
        assert case.operation.label in allowed, f"refused the admin: {response.text}"
    return None


def validation_errors_name_the_field(ctx: Any, response: Any, case: Any) -> bool | None:
    """A 422 lists its errors, each with the ``loc`` of the field it is about."""
    if response.status_code != 422:
        return None
    detail = response.json().get("detail")
    assert isinstance(detail, list) and detail, f"a 422 without a list of fields: {response.text}"
    for item in detail:
        assert isinstance(item, dict) and item.get("loc"), f"a 422 naming no field: {item}"
    return None


# Starlette answers a 405 with the Allow header of the first route whose path matches, not
# of all of them (GET and POST /api/users are two routes: `OPTIONS` gets `Allow: GET`).
# Listing every method needs the app factory (app/web.py), not a route: reported, excluded.
EXCLUDED = [allow_header_conformance]
SEMANTIC_422 = {
    # The scenario document is the scenario file format, parsed by the engine (every field
    # checked, the platform's tilt limit): a 422 for a document the OpenAPI cannot describe.
    "POST /api/scenarios",
    "PUT /api/scenarios/{scenario_id}",
    # `to` before `from` is a 422 no JSON Schema can express.
    "GET /api/sessions/{session_id}/telemetry",
    # A birth date after today or before 1900: a date's format has no bounds in JSON Schema.
    "POST /api/patients",
    "PATCH /api/patients/{patient_id}",
}
"""Operations where a schema-valid request may fairly be refused (positive_data_acceptance
would call every such 422 a bug)."""


def _call_and_check(case: Any, clinic: Clinic) -> None:
    try:
        response = case.call(base_url=BASE_URL, session=clinic.http, headers=clinic.headers)
    finally:
        clinic.restore_caller()
    excluded = list(EXCLUDED)
    if case.operation.label in SEMANTIC_422:
        excluded.append(positive_data_acceptance)
    case.validate_response(
        response,
        additional_checks=[the_caller_stays_signed_in, validation_errors_name_the_field],
        excluded_checks=excluded,
    )


FUZZ = settings(
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=list(HealthCheck),
)


def test_a_second_session_cannot_start_while_one_runs(clinic: Clinic) -> None:
    """Run first, on a rig no generated request has touched yet."""
    client = clinic.client
    auth = clinic.headers
    base = client.get("/api/sessions/1", headers=auth).json()
    keys = ("patient_id", "wheelchair_id", "scenario_id", "scheduled_at", "rider")
    body = {key: base[key] for key in keys}
    first, second = (
        client.post("/api/sessions", headers=auth, json=body).json()["id"] for _ in "ab"
    )
    started = client.post(f"/api/sessions/{first}/start", headers=auth)
    assert started.status_code == 200, started.text
    assert started.json()["session"]["state"] == "running"
    refused = client.post(f"/api/sessions/{second}/start", headers=auth)
    assert refused.status_code == 409, refused.text
    assert refused.json()["detail"] == f"session {first} is running: stop it first"
    again = client.post(f"/api/sessions/{first}/start", headers=auth)
    assert again.status_code == 409, again.text
    stopped = client.post(f"/api/sessions/{first}/stop", headers=auth)
    assert stopped.status_code == 200 and stopped.json()["session"]["state"] == "completed"
    assert client.get(f"/api/sessions/{second}", headers=auth).json()["state"] == "scheduled"


# The control routes first, while session 1 is still scheduled (the CRUD run may delete it).
@schema.include(path_regex=CONTROL).parametrize()
@settings(FUZZ, max_examples=10)
def test_control_answers_within_its_schema(case: Any, clinic: Clinic) -> None:
    _call_and_check(case, clinic)


@schema.exclude(path_regex=CONTROL).parametrize()
@settings(FUZZ, max_examples=25)
def test_api_answers_within_its_schema(case: Any, clinic: Clinic) -> None:
    _call_and_check(case, clinic)
