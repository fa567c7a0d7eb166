"""The embedded 3-D view on another site: its address and the ticket in its path.

A cross-site frame gets no cookies, so ``GET /api/viewer/embed`` gives it a URL with a
ticket (app/security/viewer_ticket.py) that is worth exactly the login it came from.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import viser
from fastapi.testclient import TestClient
from pydantic import ValidationError
from sqlalchemy import select, update
from sqlalchemy.orm import Session, sessionmaker
from starlette.testclient import WebSocketDenialResponse
from starlette.websockets import WebSocketDisconnect

from app.api.routes.viewer_proxy import ESTOP_BRIDGE, FRAME_CAP, RedactTickets, embed_origin
from app.db.models import User
from app.security.auth import Principal, create_api_token, revoke_user_tokens
from app.security.viewer_ticket import ViewerTickets
from app.settings import Settings
from tests.app.conftest import clean_settings

SUBPROTOCOL = f"viser-v{viser.__version__}"
LOOPBACK = {"Host": "127.0.0.1:8000"}


@pytest.mark.parametrize(
    ("setting", "host", "expected"),
    [
        ("auto", "127.0.0.1:8000", "http://localhost:8000"),
        ("auto", "localhost:8000", "http://127.0.0.1:8000"),
        ("auto", "LOCALHOST", "http://127.0.0.1"),
        ("auto", "clinic.example:443", None),  # no twin known: same origin
        ("same", "127.0.0.1:8000", None),
        ("https://view.clinic.example", "clinic.example", "https://view.clinic.example"),
    ],
)
def test_embed_origin(setting: str, host: str, expected: str | None) -> None:
    assert embed_origin(setting, "http", host) == expected


@pytest.mark.parametrize("bad", ["http://x/path", "ftp://x", "view.example", "http://a b"])
def test_viewer_origin_setting_is_validated(bad: str, tmp_path: Path) -> None:
    with pytest.raises(ValidationError, match="viewer_origin must be auto, same or an origin"):
        Settings(data_dir=tmp_path, viewer_origin=bad)


class _User:
    active = True


def test_a_ticket_cannot_be_forged_or_moved_to_another_login() -> None:
    tickets = ViewerTickets(key=b"k" * 32)
    principal = Principal(user=_User(), via="cookie", login_session_id=7)  # type: ignore[arg-type]
    ticket = tickets.mint(principal)
    kind_id, mac = ticket.split(".")
    assert kind_id == "s7" and len(mac) == 43
    other = ViewerTickets(key=b"j" * 32).mint(principal)
    assert other != ticket  # another app start, another key
    # Resolving needs the database only for a well-formed, correctly signed ticket.
    for forged in (
        f"s8.{mac}",
        f"t7.{mac}",
        ticket[:-1] + ("A" if ticket[-1] != "A" else "B"),
        "s7",
        "",
        "s07." + mac,
    ):
        assert tickets.resolve(None, forged, 60.0) is None  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="without a login session or token"):
        tickets.mint(Principal(user=_User(), via="cookie"))  # type: ignore[arg-type]


@pytest.fixture
def settings(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Settings:
    """The 3-D view on, the live page's default ``viewer_origin`` (auto)."""
    return clean_settings(tmp_path, monkeypatch, viewer=True, viewer_port=0)


@pytest.fixture
def viewer_client(client: TestClient, make_user: Callable[..., object]) -> Iterator[TestClient]:
    make_user("observer", "otto")
    with client:
        yield client


def test_the_frame_signs_in_with_its_ticket_alone(
    viewer_client: TestClient, login: Callable[..., str]
) -> None:
    client = viewer_client
    assert client.get("/api/viewer/embed").status_code == 401
    csrf = login(client, "otto")
    same = client.get("/api/viewer/embed").json()  # the test client's host: no twin
    assert same == {"url": "/viewer/", "cross_site": False}
    embed = client.get("/api/viewer/embed", headers=LOOPBACK).json()
    assert embed["cross_site"] is True
    prefix = "http://localhost:8000/viewer/t/"
    assert embed["url"].startswith(prefix) and embed["url"].endswith("/")
    path = embed["url"][len("http://localhost:8000") :]
    cookies = dict(client.cookies)
    client.cookies.clear()  # a cross-site frame sends none
    page = client.get(path)
    assert page.status_code == 200, page.text
    assert "<title>Viser</title>" in page.text
    assert ESTOP_BRIDGE.decode() in page.text  # Escape in the frame reaches the E-STOP
    assert FRAME_CAP.decode() in page.text  # and it caps its own frames without a GPU
    assert client.get("/viewer/", headers={"Accept": "application/json"}).status_code == 401
    tampered = path[:-2] + ("A" if path[-2] != "A" else "B") + "/"  # same length: the HMAC
    assert client.get(tampered).status_code == 401
    ws_path = path.rstrip("/")  # viser's client: its page's URL, one trailing slash cut
    with client.websocket_connect(ws_path, subprotocols=[SUBPROTOCOL]) as ws:
        assert ws.accepted_subprotocol == SUBPROTOCOL
        assert len(ws.receive_bytes()) > 0
        for name, value in cookies.items():
            client.cookies.set(name, value)
        assert client.post("/api/auth/logout", headers={"X-CSRF-Token": csrf}).status_code == 204
        t0 = time.monotonic()
        with pytest.raises(WebSocketDisconnect) as closed:
            while True:
                ws.receive_bytes()
        assert closed.value.code == 4401 and time.monotonic() - t0 < 3.0
    client.cookies.clear()
    assert client.get(path).status_code == 401  # the login ended: so did its ticket
    with (
        pytest.raises(WebSocketDenialResponse) as denied,
        client.websocket_connect(ws_path, subprotocols=[SUBPROTOCOL]),
    ):
        pass
    assert denied.value.status_code == 401


def test_a_token_ticket_dies_with_its_token_and_a_deactivated_user_with_the_login(
    viewer_client: TestClient, db_factory: sessionmaker[Session], login: Callable[..., str]
) -> None:
    client = viewer_client
    with db_factory() as db:
        user = db.scalar(select(User).where(User.username == "otto"))
        assert user is not None
        _, token = create_api_token(db, user, "wall screen")
        db.commit()
    bearer = {"Authorization": f"Bearer {token}", **LOOPBACK}
    embed = client.get("/api/viewer/embed", headers=bearer).json()
    path = embed["url"][len("http://localhost:8000") :]
    assert path.startswith("/viewer/t/t")  # minted from the token, not a login
    assert client.get(path).status_code == 200
    with db_factory() as db:
        revoke_user_tokens(db, user.id)
        db.commit()
    assert client.get(path).status_code == 401
    login(client, "otto")
    path = client.get("/api/viewer/embed", headers=LOOPBACK).json()["url"][21:]
    client.cookies.clear()
    assert client.get(path).status_code == 200
    with db_factory() as db:
        db.execute(update(User).where(User.id == user.id).values(active=False))
        db.commit()
    assert client.get(path).status_code == 401


def test_a_ticket_socket_from_another_origin_is_refused(
    viewer_client: TestClient, login: Callable[..., str]
) -> None:
    client = viewer_client
    login(client, "otto")
    path = client.get("/api/viewer/embed", headers=LOOPBACK).json()["url"][21:]
    client.cookies.clear()
    evil = {"Origin": "http://evil.example"}
    with (
        pytest.raises(WebSocketDenialResponse) as denied,
        client.websocket_connect(path.rstrip("/"), subprotocols=[SUBPROTOCOL], headers=evil),
    ):
        pass
    assert denied.value.status_code == 403


def test_the_access_log_never_shows_a_ticket() -> None:
    record = logging.LogRecord(
        "uvicorn.access",
        logging.INFO,
        "",
        0,
        '%s - "%s %s HTTP/%s" %d',
        ("127.0.0.1:5", "GET", "/viewer/t/s7.abcDEF_-x/index.html?x=1", "1.1", 200),
        None,
    )
    assert RedactTickets().filter(record)
    assert record.getMessage() == '127.0.0.1:5 - "GET /viewer/t/…/index.html?x=1 HTTP/1.1" 200'
