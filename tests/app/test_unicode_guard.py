"""Lone UTF-16 surrogates in a JSON body are a 422 that names them, never a 500, on every
route that takes text (app/security/unicode_guard.py; issue 15 item 2)."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from app.security.unicode_guard import lone_surrogate
from tests.app.conftest import Login, MakeUser

JSON = {"content-type": "application/json"}


def test_lone_surrogates_are_found_in_values_and_keys() -> None:
    assert lone_surrogate({"a": ["ok", {"b": "x\ud800"}]}) == "U+D800"
    assert lone_surrogate({"\udfff": 1}) == "U+DFFF"
    assert lone_surrogate({"name": "\U0001f600 emoji is a pair, not a lone half"}) is None
    assert lone_surrogate([1, 2.5, None, True]) is None


def test_login_with_a_lone_surrogate_is_a_422_and_the_connection_lives(
    client: TestClient,
) -> None:
    body = b'{"username": "\\ud800", "password": "x"}'
    r = client.post("/api/auth/login", content=body, headers=JSON)
    assert r.status_code == 422
    assert "U+D800" in r.json()["detail"][0]["msg"]
    # the next request on the same client is answered normally
    assert client.get("/api/health").status_code == 200


def test_an_escaped_backslash_is_not_a_surrogate(client: TestClient) -> None:
    """``"\\\\ud800"`` is the six characters \\ud800, valid text: the route judges it."""
    body = b'{"username": "nobody", "password": "\\\\ud800"}'
    r = client.post("/api/auth/login", content=body, headers=JSON)
    assert r.status_code == 401


def test_a_surrogate_pair_is_valid_text(client: TestClient) -> None:
    body = b'{"username": "nobody", "password": "\\ud83d\\ude00"}'
    assert client.post("/api/auth/login", content=body, headers=JSON).status_code == 401


@pytest.mark.parametrize(
    ("path", "body"),
    [
        ("/api/patients", b'{"identifier": "MRN-1", "full_name": "A\\udc00", "body_mass_kg": 70}'),
        ("/api/users", b'{"username": "u\\ud801", "password": "long-enough-pw"}'),
        ("/api/auth/tokens", b'{"name": "\\udbff"}'),
        ("/api/sessions", b'{"patient_id": 1, "scenario_id": 1, "notes": "\\ud800"}'),
    ],
)
def test_every_text_route_refuses_them(
    client: TestClient, make_user: MakeUser, login: Login, path: str, body: bytes
) -> None:
    make_user("admin", "root")
    csrf = login(client, "root")
    r = client.post(path, content=body, headers={**JSON, "X-CSRF-Token": csrf})
    assert r.status_code == 422, r.text
    assert r.json()["detail"][0]["type"] == "unicode"


def test_a_validation_error_echoing_non_ascii_input_is_encodable(client: TestClient) -> None:
    """FastAPI's 422 echoes the input; rendered ASCII-escaped it is valid JSON whatever
    the input held."""
    r = client.post("/api/auth/login", json={"username": "Zoë", "password": 5})
    assert r.status_code == 422
    assert r.content.isascii()
    assert any(e.get("input") == 5 for e in r.json()["detail"])
