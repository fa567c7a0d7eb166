"""Request bodies over their route's limit are refused with 413 before they are read
(app/security/body_limit.py; issue 15 item 1, issue 13: no request may stall the web side
long enough to look hung)."""

from __future__ import annotations

from collections.abc import Iterator

from fastapi.testclient import TestClient

from app.security.body_limit import DEFAULT_LIMIT_BYTES, LARGE_LIMIT_BYTES, limit_for


def test_the_limits_per_path() -> None:
    assert limit_for("/api/auth/login") == DEFAULT_LIMIT_BYTES == 1 << 20
    assert limit_for("/api/scenarios") == LARGE_LIMIT_BYTES == 16 << 20
    assert limit_for("/api/scenarios/7") == LARGE_LIMIT_BYTES
    assert limit_for("/api/riders") == LARGE_LIMIT_BYTES
    assert limit_for("/api/scenariosX") == DEFAULT_LIMIT_BYTES  # a prefix is a whole segment


def test_a_declared_body_over_the_limit_is_refused_unauthenticated(client: TestClient) -> None:
    body = b'{"username": "' + b"a" * DEFAULT_LIMIT_BYTES + b'", "password": "x"}'
    r = client.post("/api/auth/login", content=body, headers={"content-type": "application/json"})
    assert r.status_code == 413
    assert r.json() == {"detail": f"request body too large: the limit here is {1 << 20} bytes"}


def test_a_body_at_the_limit_reaches_the_route(client: TestClient) -> None:
    pad = DEFAULT_LIMIT_BYTES - len(b'{"username": "", "password": "x"}')
    body = b'{"username": "' + b"a" * pad + b'", "password": "x"}'
    assert len(body) == DEFAULT_LIMIT_BYTES
    r = client.post("/api/auth/login", content=body, headers={"content-type": "application/json"})
    assert r.status_code != 413  # the route judges it (a user name that long is refused)


def test_a_streamed_body_is_cut_off_at_the_limit(client: TestClient) -> None:
    """No Content-Length (chunked): counted as it arrives, refused once past the limit."""

    def chunks() -> Iterator[bytes]:
        for _ in range(64):  # 4 MiB in 64 kB chunks, more than the 1 MiB allowed
            yield b"x" * 65536

    r = client.post(
        "/api/auth/login", content=chunks(), headers={"content-type": "application/json"}
    )
    assert r.status_code == 413


def test_scenario_files_may_be_larger(client: TestClient) -> None:
    body = b"[" + b" " * (2 * DEFAULT_LIMIT_BYTES) + b"]"  # 2 MiB: over the default
    r = client.post("/api/scenarios", content=body, headers={"content-type": "application/json"})
    assert r.status_code == 401  # not refused for its size: for the missing login
    over = b" " * (LARGE_LIMIT_BYTES + 1)
    r = client.post("/api/scenarios", content=over, headers={"content-type": "application/json"})
    assert r.status_code == 413
