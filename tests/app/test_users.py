"""Staff accounts: the admin-only API and ``wheelsim user add | list``."""

from __future__ import annotations

import io
import json
import sqlite3
from collections.abc import Callable
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from app.cli.main import main
from app.db import migrate
from app.db.engine import make_engine, make_session_factory
from app.db.models import ApiToken, AuditEntry, LoginSession, User
from app.security.passwords import verify_password
from tests.app.conftest import Login, MakeUser

PASSWORD = "correct-horse-battery"
NEW_USER = {
    "username": "n.ew",
    "display_name": "New Person",
    "role": "clinician",
    "password": "ten-chars!",
}


@pytest.fixture
def admin(client: TestClient, make_user: MakeUser, login: Login) -> tuple[User, TestClient]:
    """An admin signed in on ``client``, which sends the CSRF header from now on."""
    user = make_user("admin", "boss", PASSWORD)
    client.headers["X-CSRF-Token"] = login(client, "boss", PASSWORD)
    return user, client


def _signed_in(make_client: Callable[..., TestClient], login: Login, username: str) -> TestClient:
    other = make_client()
    other.headers["X-CSRF-Token"] = login(other, username, PASSWORD)
    return other


def _user(db_factory: sessionmaker[Session], user_id: int) -> User:
    with db_factory() as db:
        user = db.get(User, user_id)
        assert user is not None
        return user


# -- who may ------------------------------------------------------------------------------


@pytest.mark.parametrize("role", ["observer", "clinician"])
def test_only_admins_manage_users(
    client: TestClient, make_user: MakeUser, login: Login, role: str
) -> None:
    someone = make_user(role, "someone", PASSWORD)
    client.headers["X-CSRF-Token"] = login(client, "someone", PASSWORD)
    replies = [
        client.get("/api/users"),
        client.post("/api/users", json=NEW_USER),
        client.get(f"/api/users/{someone.id}"),
        client.patch(f"/api/users/{someone.id}", json={"role": "admin"}),
        client.delete(f"/api/users/{someone.id}"),
    ]
    assert [r.status_code for r in replies] == [403] * 5
    assert replies[0].json() == {"detail": "only an admin may manage users"}


def test_signed_out_is_401(client: TestClient) -> None:
    assert client.get("/api/users").status_code == 401
    assert client.post("/api/users", json=NEW_USER).status_code == 401


# -- create, read, list -------------------------------------------------------------------


def test_admin_creates_reads_and_lists(
    admin: tuple[User, TestClient], db_factory: sessionmaker[Session]
) -> None:
    boss, client = admin
    reply = client.post("/api/users", json=NEW_USER)
    assert reply.status_code == 201
    created = reply.json()
    assert set(created) == {"id", "username", "display_name", "role", "active", "created_at"}
    assert created["username"] == "n.ew" and created["role"] == "clinician" and created["active"]
    stored = _user(db_factory, created["id"])
    assert stored.password_hash.startswith("$argon2id$")
    assert verify_password(stored.password_hash, "ten-chars!")

    assert client.get(f"/api/users/{created['id']}").json() == created
    listed = client.get("/api/users")
    assert [u["username"] for u in listed.json()] == ["boss", "n.ew"]
    for reply in (listed, client.get(f"/api/users/{boss.id}")):
        assert "password" not in reply.text and "$argon2" not in reply.text
    with db_factory() as db:
        [entry] = db.scalars(select(AuditEntry).where(AuditEntry.action == "user.create"))
    assert entry.username == "boss" and entry.target_id == str(created["id"])
    assert entry.detail == {"username": "n.ew", "role": "clinician"}


@pytest.mark.parametrize("username", ["n.ew", "N.EW"])
def test_duplicate_user_name_is_409(admin: tuple[User, TestClient], username: str) -> None:
    _, client = admin
    assert client.post("/api/users", json=NEW_USER).status_code == 201
    reply = client.post("/api/users", json={**NEW_USER, "username": username})
    assert reply.status_code == 409
    assert "taken" in reply.json()["detail"]


@pytest.mark.parametrize(
    "change",
    [
        {"password": "nine-char"},  # < 10
        {"username": "has space"},
        {"username": ""},
        {"role": "superuser"},
        {"password_hash": "$argon2id$forged"},  # unknown fields are refused
    ],
)
def test_create_validates(admin: tuple[User, TestClient], change: dict[str, str]) -> None:
    _, client = admin
    assert client.post("/api/users", json={**NEW_USER, **change}).status_code == 422


def test_unknown_id_is_404(admin: tuple[User, TestClient]) -> None:
    _, client = admin
    assert client.get("/api/users/999").json() == {"detail": "no user 999"}
    assert client.patch("/api/users/999", json={"role": "observer"}).status_code == 404
    assert client.delete("/api/users/999").status_code == 404


# -- update, reset, deactivate ------------------------------------------------------------


def test_update_role_and_display_name(
    admin: tuple[User, TestClient], make_user: MakeUser, db_factory: sessionmaker[Session]
) -> None:
    _, client = admin
    target = make_user("clinician", "j.doe", PASSWORD)
    reply = client.patch(
        f"/api/users/{target.id}", json={"role": "observer", "display_name": "Jo", "active": None}
    )
    assert reply.status_code == 200
    assert (reply.json()["role"], reply.json()["display_name"], reply.json()["active"]) == (
        "observer",
        "Jo",
        True,
    )
    with db_factory() as db:
        [entry] = db.scalars(select(AuditEntry).where(AuditEntry.action == "user.update"))
    assert entry.detail == {"display_name": ["", "Jo"], "role": ["clinician", "observer"]}


def test_password_reset_ends_the_users_sessions(
    admin: tuple[User, TestClient],
    make_client: Callable[..., TestClient],
    make_user: MakeUser,
    login: Login,
) -> None:
    _, client = admin
    target = make_user("clinician", "j.doe", PASSWORD)
    theirs = _signed_in(make_client, login, "j.doe")
    reply = client.patch(f"/api/users/{target.id}", json={"password": "a-brand-new-one"})
    assert reply.status_code == 200
    assert theirs.get("/api/me").status_code == 401
    assert client.get("/api/me").status_code == 200  # the admin's own session stays
    fresh = make_client()
    assert (
        fresh.post("/api/auth/login", json={"username": "j.doe", "password": PASSWORD}).status_code
        == 401
    )
    login(fresh, "j.doe", "a-brand-new-one")


def test_reset_password_follows_the_policy(
    admin: tuple[User, TestClient], make_user: MakeUser
) -> None:
    _, client = admin
    target = make_user("clinician", "j.doe", PASSWORD)
    assert client.patch(f"/api/users/{target.id}", json={"password": "short"}).status_code == 422


@pytest.mark.parametrize("how", ["delete", "patch"])
def test_deactivation_ends_sessions_and_revokes_tokens(
    admin: tuple[User, TestClient],
    make_client: Callable[..., TestClient],
    make_user: MakeUser,
    login: Login,
    db_factory: sessionmaker[Session],
    how: str,
) -> None:
    _, client = admin
    target = make_user("clinician", "j.doe", PASSWORD)
    theirs = _signed_in(make_client, login, "j.doe")
    token = theirs.post("/api/auth/tokens", json={"name": "script"}).json()["token"]
    if how == "delete":
        assert client.delete(f"/api/users/{target.id}").status_code == 204
    else:
        assert client.patch(f"/api/users/{target.id}", json={"active": False}).status_code == 200
    assert theirs.get("/api/me").status_code == 401
    script = make_client(headers={"Authorization": f"Bearer {token}"})
    assert script.get("/api/me").status_code == 401
    assert not _user(db_factory, target.id).active  # kept, for the audit log
    with db_factory() as db:
        assert all(
            s.ended_at is not None
            for s in db.scalars(select(LoginSession).where(LoginSession.user_id == target.id))
        )
        assert all(t.revoked for t in db.scalars(select(ApiToken)))
    again = make_client().post("/api/auth/login", json={"username": "j.doe", "password": PASSWORD})
    assert again.status_code == 401
    # Reactivated: may sign in again (the old token stays revoked).
    assert client.patch(f"/api/users/{target.id}", json={"active": True}).json()["active"]
    login(make_client(), "j.doe", PASSWORD)
    assert script.get("/api/me").status_code == 401


def test_the_last_active_admin_cannot_demote_or_deactivate_themselves(
    admin: tuple[User, TestClient], make_user: MakeUser
) -> None:
    boss, client = admin
    make_user("admin", "retired", PASSWORD, active=False)  # inactive admins do not count
    for reply in (
        client.patch(f"/api/users/{boss.id}", json={"role": "clinician"}),
        client.patch(f"/api/users/{boss.id}", json={"active": False}),
        client.delete(f"/api/users/{boss.id}"),
    ):
        assert reply.status_code == 409
        assert "last active admin" in reply.json()["detail"]
    assert client.get(f"/api/users/{boss.id}").json()["role"] == "admin"


def test_with_a_second_admin_one_may_step_down(
    admin: tuple[User, TestClient], make_user: MakeUser
) -> None:
    boss, client = admin
    make_user("admin", "deputy", PASSWORD)
    reply = client.patch(f"/api/users/{boss.id}", json={"role": "clinician"})
    assert reply.status_code == 200 and reply.json()["role"] == "clinician"
    assert client.get("/api/users").status_code == 403  # the role applies at once


# -- the command line ---------------------------------------------------------------------


@pytest.fixture
def db_url(tmp_path: Path) -> str:
    url = f"sqlite:///{tmp_path / 'clinic.db'}"
    migrate.upgrade(url)
    return url


def _stored(url: str, username: str) -> User:
    engine = make_engine(url)
    try:
        with make_session_factory(engine)() as db:
            user = db.scalar(select(User).where(User.username == username))
            assert user is not None
            return user
    finally:
        engine.dispose()


def test_cli_add_with_password_stdin(
    db_url: str, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr("sys.stdin", io.StringIO("a-long-password\n"))
    argv = ["user", "add", "--role", "admin", "--display-name", "First Admin"]
    assert main([*argv, "--password-stdin", "--db", db_url, "first.admin"]) == 0
    out = capsys.readouterr().out
    assert "created admin first.admin" in out and "a-long-password" not in out
    user = _stored(db_url, "first.admin")
    assert user.role == "admin" and user.display_name == "First Admin"
    assert user.password_hash.startswith("$argon2id$")
    assert verify_password(user.password_hash, "a-long-password")

    assert main(["user", "list", "--db", db_url, "--json"]) == 0
    [row] = json.loads(capsys.readouterr().out)
    assert row["username"] == "first.admin" and row["role"] == "admin"
    assert "password_hash" not in row
    assert main(["user", "list", "--db", db_url]) == 0
    assert "first.admin" in capsys.readouterr().out


def test_cli_generates_a_password_off_a_terminal(
    db_url: str, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr("sys.stdin", io.StringIO(""))  # not a TTY, no --password-stdin
    assert main(["user", "add", "--role", "observer", "--db", db_url, "--json", "w.atcher"]) == 0
    shown = json.loads(capsys.readouterr().out)
    password = shown["password"]
    assert isinstance(password, str) and len(password) >= 16
    assert verify_password(_stored(db_url, "w.atcher").password_hash, password)


def test_cli_asks_twice_on_a_terminal(
    db_url: str, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr("sys.stdin.isatty", lambda: True)
    answers = iter(["typed-password", "typed-passwort"])
    monkeypatch.setattr("getpass.getpass", lambda prompt="": next(answers))
    assert main(["user", "add", "--role", "clinician", "--db", db_url, "j.doe"]) == 2
    assert capsys.readouterr().err.strip() == "wheelsim user: the two passwords differ"
    answers = iter(["typed-password", "typed-password"])
    assert main(["user", "add", "--role", "clinician", "--db", db_url, "j.doe"]) == 0
    assert verify_password(_stored(db_url, "j.doe").password_hash, "typed-password")


@pytest.mark.parametrize(
    ("argv", "stdin", "needle"),
    [
        (["--role", "admin", "bad name"], "a-long-password\n", "NAME"),
        (["--role", "admin", "ok.name"], "short\n", "password"),
        (["--role", "admin", "ok.name"], "\n", "no password"),
    ],
)
def test_cli_user_errors_are_one_line(
    db_url: str,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    argv: list[str],
    stdin: str,
    needle: str,
) -> None:
    monkeypatch.setattr("sys.stdin", io.StringIO(stdin))
    assert main(["user", "add", "--password-stdin", "--db", db_url, *argv]) == 2
    err = capsys.readouterr().err
    assert needle in err and err.count("\n") == 1


def test_cli_refuses_a_duplicate_and_an_unmigrated_database(
    db_url: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    for expected in (0, 2):
        monkeypatch.setattr("sys.stdin", io.StringIO("a-long-password\n"))
        argv = ["user", "add", "--role", "admin", "--password-stdin", "--db", db_url, "J.Doe"]
        assert main(argv) == expected
    assert "is taken" in capsys.readouterr().err
    missing = tmp_path / "missing.db"
    assert main(["user", "list", "--db", f"sqlite:///{missing}"]) == 2
    assert "no database at" in capsys.readouterr().err
    assert not missing.exists()  # not created empty by asking
    sqlite3.connect(tmp_path / "empty.db").close()
    assert main(["user", "list", "--db", f"sqlite:///{tmp_path / 'empty.db'}"]) == 2
    assert "no schema yet: run `wheelsim db upgrade`" in capsys.readouterr().err
