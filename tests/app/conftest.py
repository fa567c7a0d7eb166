"""Fixtures for the clinic app's route tests (every ``tests/app`` module may use them).

- ``settings``: ``Settings`` on a fresh ``tmp_path`` (no rig, no viewer); ``WHEELSIM_*``
  variables of the environment are ignored, so a test never touches a real database.
- ``db_factory``: the session factory on a fresh SQLite file with every table created.
- ``make_user(role, username, password)``: adds an account and returns it.
- ``api_app``: the real app (``app.web.create_app``) on these services, with its own
  :class:`LoginRateLimiter`. Its lifespan (built-in scenarios, engine, recorder) runs
  only inside ``with TestClient(api_app)``; the plain ``client`` does not start it.
- ``client`` (``http://testserver``) and ``make_client(**kwargs)`` for a second browser,
  another client address (``client=("10.0.0.2", 50000)``) or ``base_url="https://…"``.
- ``login(client, username, password) -> csrf_token``: signs ``client`` in (cookie set).
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient
from sqlalchemy.orm import Session, sessionmaker

from app.db.engine import make_engine, make_session_factory
from app.db.models import Base, User
from app.security.passwords import hash_password
from app.security.ratelimit import LoginRateLimiter
from app.services.container import Services
from app.settings import Settings
from app.web import create_app

DEFAULT_PASSWORD = "correct-horse-battery"

MakeUser = Callable[..., User]
Login = Callable[[TestClient, str, str], str]


def clean_settings(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, **fields: Any) -> Settings:
    """Settings on ``tmp_path`` with no ``WHEELSIM_*`` from the environment (but the
    compiled-build switch: CI's require stays), no rig, and ``fields``."""
    for name in list(os.environ):
        if name.upper().startswith("WHEELSIM_") and name != "WHEELSIM_NATIVE":
            monkeypatch.delenv(name)
    return Settings(**{"data_dir": tmp_path, "rig": "none", "viewer": False, **fields})


@pytest.fixture
def settings(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Settings:
    return clean_settings(tmp_path, monkeypatch)


@pytest.fixture
def db_factory(settings: Settings) -> Iterator[sessionmaker[Session]]:
    engine = make_engine(settings.database_url)
    Base.metadata.create_all(engine)
    yield make_session_factory(engine)
    engine.dispose()


@pytest.fixture
def make_user(db_factory: sessionmaker[Session]) -> MakeUser:
    numbers = itertools.count(1)

    def make(
        role: str = "clinician",
        username: str | None = None,
        password: str = DEFAULT_PASSWORD,
        *,
        display_name: str = "",
        active: bool = True,
    ) -> User:
        user = User(
            username=username or f"{role}{next(numbers)}",
            display_name=display_name,
            role=role,
            password_hash=hash_password(password),
            active=active,
        )
        with db_factory() as db:
            db.add(user)
            db.commit()
        return user

    return make


@pytest.fixture
def api_app(settings: Settings, db_factory: sessionmaker[Session]) -> FastAPI:
    services = Services(
        settings=settings,
        session_factory=db_factory,
        login_limiter=LoginRateLimiter(settings.login_attempts_per_minute),
    )
    return create_app(settings, services)


@pytest.fixture
def make_client(api_app: FastAPI) -> Iterator[Callable[..., TestClient]]:
    clients: list[TestClient] = []

    def make(**kwargs: Any) -> TestClient:
        client = TestClient(api_app, **kwargs)
        clients.append(client)
        return client

    yield make
    for client in clients:
        client.close()


@pytest.fixture
def client(make_client: Callable[..., TestClient]) -> TestClient:
    return make_client()


@pytest.fixture
def login() -> Login:
    def sign_in(client: TestClient, username: str, password: str = DEFAULT_PASSWORD) -> str:
        reply = client.post("/api/auth/login", json={"username": username, "password": password})
        assert reply.status_code == 200, reply.text
        csrf: str = reply.json()["csrf_token"]
        return csrf

    return sign_in
