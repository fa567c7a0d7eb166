"""Signing in: passwords, the session cookie, idle logoff, API tokens, CSRF, rate limits."""

from __future__ import annotations

import datetime as dt
import hashlib
import time
from collections.abc import Callable

import anyio
import pytest
from argon2 import PasswordHasher
from fastapi import FastAPI
from fastapi.testclient import TestClient
from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from app.db.models import ApiToken, AuditEntry, LoginSession, utcnow
from app.security.csrf import CSRF_FAILED
from app.security.passwords import (
    averify_password,
    generate_password,
    hash_password,
    needs_rehash,
    verify_or_dummy,
    verify_password,
)
from app.security.ratelimit import LoginRateLimiter
from tests.app.conftest import Login, MakeUser

PASSWORD = "correct-horse-battery"
INVALID = "invalid user name or password"


class ManualClock:
    def __init__(self) -> None:
        self.t_s = 1000.0

    def __call__(self) -> float:
        return self.t_s


def _post_login(client: TestClient, username: str, password: str = PASSWORD) -> int:
    reply = client.post("/api/auth/login", json={"username": username, "password": password})
    code: int = reply.status_code
    return code


def _audit(db_factory: sessionmaker[Session], action: str) -> list[AuditEntry]:
    with db_factory() as db:
        return list(db.scalars(select(AuditEntry).where(AuditEntry.action == action)))


def _login_sessions(db_factory: sessionmaker[Session]) -> list[LoginSession]:
    with db_factory() as db:
        return list(db.scalars(select(LoginSession).order_by(LoginSession.id)))


# -- passwords ---------------------------------------------------------------------------


def test_hash_is_argon2id_with_the_documented_parameters() -> None:
    h = hash_password("s3cret-enough")
    assert h.startswith("$argon2id$v=19$m=65536,t=3,p=4$")
    assert verify_password(h, "s3cret-enough")
    assert not verify_password(h, "s3cret-enougH")
    assert not verify_password("not a hash", "s3cret-enough")
    assert not needs_rehash(h)
    weaker = PasswordHasher(time_cost=1, memory_cost=8192, parallelism=1).hash("x")
    assert needs_rehash(weaker)


def test_unknown_user_costs_a_verification_too() -> None:
    h = hash_password("s3cret-enough")
    verify_or_dummy(None, "warm-up")  # builds the dummy hash once

    def best_of_3(fn: Callable[[], bool]) -> float:
        times = []
        for _ in range(3):
            t0 = time.perf_counter()
            assert fn() is False
            times.append(time.perf_counter() - t0)
        return min(times)

    known = best_of_3(lambda: verify_or_dummy(h, "wrong"))
    unknown = best_of_3(lambda: verify_or_dummy(None, "wrong"))
    # Same hash parameters: the same work. Without the dummy it would be ~1000× faster.
    assert unknown > 0.3 * known


def test_averify_password_runs_off_the_loop() -> None:
    h = hash_password("s3cret-enough")

    async def main() -> tuple[bool, bool, bool]:
        return (
            await averify_password(h, "s3cret-enough"),
            await averify_password(h, "nope"),
            await averify_password(None, "s3cret-enough"),
        )

    assert anyio.run(main) == (True, False, False)


def test_generated_passwords_are_long_readable_and_differ() -> None:
    words = {generate_password() for _ in range(50)}
    assert len(words) == 50
    for word in words:
        assert len(word) == 23 and word.count("-") == 3
        assert not set(word) & set("0o1lI")


# -- login, cookie, logout ---------------------------------------------------------------


def test_login_sets_the_cookie_and_returns_the_csrf_token(
    client: TestClient, make_user: MakeUser, db_factory: sessionmaker[Session]
) -> None:
    make_user("clinician", "j.doe", PASSWORD, display_name="Jo Doe")
    reply = client.post("/api/auth/login", json={"username": "j.doe", "password": PASSWORD})
    assert reply.status_code == 200
    body = reply.json()
    assert body["user"]["username"] == "j.doe"
    assert body["user"]["role"] == "clinician"
    assert body["idle_logoff_s"] == 900.0
    assert len(body["csrf_token"]) == 43  # 32 random bytes, base64url
    assert "password" not in reply.text and "$argon2" not in reply.text
    cookie = reply.headers["set-cookie"]
    assert cookie.startswith("wheelsim_session=")
    assert "HttpOnly" in cookie
    assert "SameSite=strict" in cookie
    assert "Path=/" in cookie
    assert "Secure" not in cookie  # plain http, secure_cookies auto
    # Only the token's SHA-256 is stored.
    token = client.cookies["wheelsim_session"]
    [row] = _login_sessions(db_factory)
    assert row.token_sha256 == hashlib.sha256(token.encode()).hexdigest()
    assert row.csrf_token == body["csrf_token"]
    [entry] = _audit(db_factory, "auth.login")
    assert entry.username == "j.doe" and entry.client == "testclient"


def test_cookie_is_secure_over_https(
    make_client: Callable[..., TestClient], make_user: MakeUser
) -> None:
    make_user("clinician", "j.doe", PASSWORD)
    https = make_client(base_url="https://testserver")
    reply = https.post("/api/auth/login", json={"username": "j.doe", "password": PASSWORD})
    assert reply.status_code == 200
    assert "Secure" in reply.headers["set-cookie"]
    assert https.get("/api/me").status_code == 200


def test_secure_cookies_setting_forces_secure(
    api_app: FastAPI, client: TestClient, make_user: MakeUser
) -> None:
    api_app.state.services.settings.secure_cookies = True
    make_user("clinician", "j.doe", PASSWORD)
    reply = client.post("/api/auth/login", json={"username": "j.doe", "password": PASSWORD})
    assert "Secure" in reply.headers["set-cookie"]


def test_wrong_password_and_unknown_user_get_the_same_401(
    client: TestClient, make_user: MakeUser, db_factory: sessionmaker[Session]
) -> None:
    make_user("clinician", "j.doe", PASSWORD)
    wrong = client.post("/api/auth/login", json={"username": "j.doe", "password": "nope"})
    unknown = client.post("/api/auth/login", json={"username": "nobody", "password": "nope"})
    assert wrong.status_code == unknown.status_code == 401
    assert wrong.json() == unknown.json() == {"detail": INVALID}
    assert "set-cookie" not in wrong.headers
    entries = _audit(db_factory, "auth.login_failed")
    assert [(e.username, e.detail["reason"]) for e in entries] == [
        ("j.doe", "wrong password"),
        ("nobody", "unknown user"),
    ]
    assert entries[0].user_id is not None and entries[1].user_id is None


def test_deactivated_user_cannot_log_in(client: TestClient, make_user: MakeUser) -> None:
    make_user("clinician", "j.doe", PASSWORD, active=False)
    reply = client.post("/api/auth/login", json={"username": "j.doe", "password": PASSWORD})
    assert reply.status_code == 401 and reply.json() == {"detail": INVALID}


@pytest.mark.parametrize(
    "body",
    [
        {"username": "", "password": "x"},
        {"username": "a" * 65, "password": "x"},
        {"username": "j doe", "password": "x"},
        {"username": "j.doe", "password": ""},
        {"username": "j.doe", "password": "x" * 1025},
    ],
)
def test_login_validates_its_fields(client: TestClient, body: dict[str, str]) -> None:
    assert client.post("/api/auth/login", json=body).status_code == 422


def test_me_and_logout(
    client: TestClient, make_user: MakeUser, login: Login, db_factory: sessionmaker[Session]
) -> None:
    make_user("observer", "watcher", PASSWORD)
    csrf = login(client, "watcher", PASSWORD)
    me = client.get("/api/me").json()
    assert me["user"]["username"] == "watcher"
    assert me["via"] == "cookie" and me["csrf_token"] == csrf
    old_cookie = client.cookies["wheelsim_session"]

    reply = client.post("/api/auth/logout", headers={"X-CSRF-Token": csrf})
    assert reply.status_code == 204
    assert "Max-Age=0" in reply.headers["set-cookie"]  # the browser drops it
    assert client.get("/api/me").status_code == 401
    [row] = _login_sessions(db_factory)
    assert row.ended_at is not None
    # The old cookie is dead for good, not just forgotten by the browser.
    client.cookies.set("wheelsim_session", old_cookie)
    assert client.get("/api/me").status_code == 401
    assert len(_audit(db_factory, "auth.logout")) == 1


def test_logging_in_again_ends_the_browsers_previous_session(
    client: TestClient, make_user: MakeUser, login: Login, db_factory: sessionmaker[Session]
) -> None:
    make_user("clinician", "j.doe", PASSWORD)
    login(client, "j.doe", PASSWORD)
    login(client, "j.doe", PASSWORD)  # exempt from the CSRF check, though the cookie is live
    first, second = _login_sessions(db_factory)
    assert first.ended_at is not None and second.ended_at is None


# -- idle logoff -------------------------------------------------------------------------


def _set_last_seen(db_factory: sessionmaker[Session], ago_s: float) -> None:
    with db_factory() as db:
        for row in db.scalars(select(LoginSession)):
            row.last_seen_at = utcnow() - dt.timedelta(seconds=ago_s)
        db.commit()


def test_a_session_used_within_the_idle_time_stays_and_is_touched(
    client: TestClient, make_user: MakeUser, login: Login, db_factory: sessionmaker[Session]
) -> None:
    make_user("clinician", "j.doe", PASSWORD)
    login(client, "j.doe", PASSWORD)
    _set_last_seen(db_factory, 899.0)
    assert client.get("/api/me").status_code == 200
    [row] = _login_sessions(db_factory)
    assert (utcnow() - row.last_seen_at).total_seconds() < 5.0


def test_idle_session_is_signed_off(
    client: TestClient, make_user: MakeUser, login: Login, db_factory: sessionmaker[Session]
) -> None:
    make_user("clinician", "j.doe", PASSWORD)
    csrf = login(client, "j.doe", PASSWORD)
    _set_last_seen(db_factory, 901.0)  # idle_logoff_s is 900
    # A state-changing request with its CSRF token gets the sign-in answer, 401.
    reply = client.post("/api/auth/tokens", json={"name": "x"}, headers={"X-CSRF-Token": csrf})
    assert reply.status_code == 401
    assert "inactivity" in reply.json()["detail"]
    [row] = _login_sessions(db_factory)
    assert row.ended_at is not None
    assert len(_audit(db_factory, "auth.idle_logoff")) == 1
    _set_last_seen(db_factory, 0.0)  # ended is ended, however fresh
    assert client.get("/api/me").status_code == 401


# -- API tokens --------------------------------------------------------------------------


def _issue_token(client: TestClient, csrf: str, name: str = "script") -> dict[str, object]:
    reply = client.post("/api/auth/tokens", json={"name": name}, headers={"X-CSRF-Token": csrf})
    assert reply.status_code == 201, reply.text
    body: dict[str, object] = reply.json()
    return body


def test_bearer_token_works_and_needs_no_csrf(
    client: TestClient,
    make_client: Callable[..., TestClient],
    make_user: MakeUser,
    login: Login,
    db_factory: sessionmaker[Session],
) -> None:
    admin = make_user("admin", "boss", PASSWORD)
    issued = _issue_token(client, login(client, "boss", PASSWORD))
    token = str(issued["token"])
    script = make_client(headers={"Authorization": f"Bearer {token}"})
    me = script.get("/api/me").json()
    assert me["via"] == "token" and me["csrf_token"] is None
    assert me["user"]["username"] == "boss"
    # A state change with the token and no CSRF header.
    reply = script.patch(f"/api/users/{admin.id}", json={"display_name": "The Boss"})
    assert reply.status_code == 200 and reply.json()["display_name"] == "The Boss"
    with db_factory() as db:
        row = db.get(ApiToken, issued["id"])
        assert row is not None
        assert row.token_sha256 == hashlib.sha256(token.encode()).hexdigest()
        assert row.last_used_at is not None
    listed = client.get("/api/auth/tokens").json()
    assert [t["name"] for t in listed] == ["script"] and "token" not in listed[0]
    assert len(_audit(db_factory, "auth.token_create")) == 1


def test_a_token_cannot_mint_tokens(
    client: TestClient, make_client: Callable[..., TestClient], make_user: MakeUser, login: Login
) -> None:
    make_user("clinician", "j.doe", PASSWORD)
    token = _issue_token(client, login(client, "j.doe", PASSWORD))["token"]
    script = make_client(headers={"Authorization": f"Bearer {token}"})
    assert script.post("/api/auth/tokens", json={"name": "child"}).status_code == 403


def test_revoked_token_is_refused(
    client: TestClient,
    make_client: Callable[..., TestClient],
    make_user: MakeUser,
    login: Login,
    db_factory: sessionmaker[Session],
) -> None:
    make_user("observer", "watcher", PASSWORD)  # observers may have tokens too
    csrf = login(client, "watcher", PASSWORD)
    issued = _issue_token(client, csrf)
    script = make_client(headers={"Authorization": f"Bearer {issued['token']}"})
    assert script.get("/api/me").status_code == 200
    assert (
        client.delete(
            f"/api/auth/tokens/{issued['id']}", headers={"X-CSRF-Token": csrf}
        ).status_code
        == 204
    )
    assert script.get("/api/me").status_code == 401
    assert client.get("/api/auth/tokens").json()[0]["revoked"] is True
    assert len(_audit(db_factory, "auth.token_revoke")) == 1


def test_someone_elses_token_is_not_found(
    make_client: Callable[..., TestClient], make_user: MakeUser, login: Login
) -> None:
    make_user("clinician", "a.one", PASSWORD)
    make_user("clinician", "b.two", PASSWORD)
    alice, bob = make_client(), make_client()
    issued = _issue_token(alice, login(alice, "a.one", PASSWORD))
    bob_csrf = login(bob, "b.two", PASSWORD)
    reply = bob.delete(f"/api/auth/tokens/{issued['id']}", headers={"X-CSRF-Token": bob_csrf})
    assert reply.status_code == 404
    assert bob.get("/api/auth/tokens").json() == []


@pytest.mark.parametrize("header", ["Bearer nonsense", "Basic Ym9zczpwdw==", "Bearer "])
def test_a_bad_authorization_header_is_401_even_beside_a_good_cookie(
    client: TestClient, make_user: MakeUser, login: Login, header: str
) -> None:
    make_user("clinician", "j.doe", PASSWORD)
    login(client, "j.doe", PASSWORD)
    # The header alone decides (else a cookie request could skip CSRF by adding one).
    assert client.get("/api/me", headers={"Authorization": header}).status_code == 401
    reply = client.post("/api/auth/tokens", json={"name": "x"}, headers={"Authorization": header})
    assert reply.status_code == 401


# -- CSRF --------------------------------------------------------------------------------


def test_cookie_requests_need_the_csrf_header(
    client: TestClient, make_user: MakeUser, login: Login
) -> None:
    make_user("clinician", "j.doe", PASSWORD)
    csrf = login(client, "j.doe", PASSWORD)
    missing = client.post("/api/auth/tokens", json={"name": "x"})
    wrong = client.post("/api/auth/tokens", json={"name": "x"}, headers={"X-CSRF-Token": "x" * 43})
    assert missing.status_code == wrong.status_code == 403
    assert missing.json() == {"detail": CSRF_FAILED}
    assert "X-CSRF-Token" in CSRF_FAILED
    for method in ("put", "patch", "delete"):
        assert client.request(method, "/api/auth/tokens/1").status_code == 403
    assert client.post("/api/auth/logout").status_code == 403
    right = client.post("/api/auth/tokens", json={"name": "x"}, headers={"X-CSRF-Token": csrf})
    assert right.status_code == 201
    assert client.get("/api/me").status_code == 200  # reads need none


def test_another_sessions_csrf_token_does_not_pass(
    make_client: Callable[..., TestClient], make_user: MakeUser, login: Login
) -> None:
    make_user("clinician", "a.one", PASSWORD)
    make_user("clinician", "b.two", PASSWORD)
    alice, bob = make_client(), make_client()
    login(alice, "a.one", PASSWORD)
    bob_csrf = login(bob, "b.two", PASSWORD)
    reply = alice.post("/api/auth/tokens", json={"name": "x"}, headers={"X-CSRF-Token": bob_csrf})
    assert reply.status_code == 403


@pytest.mark.parametrize(
    "content_type", ["application/x-www-form-urlencoded", "multipart/form-data", "text/plain"]
)
def test_login_refuses_what_a_cross_site_form_can_send(
    client: TestClient, make_user: MakeUser, content_type: str
) -> None:
    make_user("clinician", "j.doe", PASSWORD)
    reply = client.post(
        "/api/auth/login",
        content=f'{{"username": "j.doe", "password": "{PASSWORD}"}}',
        headers={"Content-Type": content_type},
    )
    assert reply.status_code == 415
    assert "set-cookie" not in reply.headers
    form = client.post("/api/auth/login", data={"username": "j.doe", "password": PASSWORD})
    assert form.status_code == 415


# -- login throttling ----------------------------------------------------------------------


def test_a_guessing_pair_is_blocked_with_backoff_by_hand() -> None:
    clock = ManualClock()
    limiter = LoginRateLimiter(3, clock=clock)
    for t_s in (0.0, 10.0):
        clock.t_s = 1000.0 + t_s
        assert limiter.reserve("j.doe", "a").wait_s == 0.0
    clock.t_s = 1020.0
    third = limiter.reserve("J.DOE", "a")  # names are case-blind: the third failure
    assert third.wait_s == 0.0
    assert third.events == (
        (
            "auth.login_throttled",
            {"address": "a", "trusted_device": False, "blocked_s": 60.0, "strike": 1},
        ),
    )
    clock.t_s = 1050.0
    assert limiter.reserve("j.doe", "a").wait_s == pytest.approx(30.0)  # blocked to 1080
    assert limiter.reserve("j.doe", "b").wait_s == 0.0  # the owner elsewhere is not
    clock.t_s = 1080.0
    for _ in range(3):  # the next streak of three blocks for twice as long
        assert limiter.reserve("j.doe", "a").wait_s == 0.0
    assert limiter.reserve("j.doe", "a").wait_s == pytest.approx(120.0)
    clock.t_s = 1200.0
    assert limiter.reserve("j.doe", "a").wait_s == 0.0
    limiter.release("j.doe", "a")  # the right password: strikes forgotten
    for _ in range(3):
        limiter.reserve("j.doe", "a")
    assert limiter.reserve("j.doe", "a").wait_s == pytest.approx(60.0)


def test_an_address_spraying_names_is_refused() -> None:
    clock = ManualClock()
    limiter = LoginRateLimiter(3, per_address=5, clock=clock)
    for i in range(5):
        assert limiter.reserve(f"guess{i}", "a").wait_s == 0.0
    clock.t_s += 15.0
    assert limiter.reserve("guess5", "a").wait_s == pytest.approx(45.0)
    assert limiter.reserve("guess5", "b").wait_s == 0.0


def test_a_name_under_attack_is_slowed_never_refused_and_its_device_is_not() -> None:
    clock = ManualClock()
    limiter = LoginRateLimiter(2, name_ceiling=6, slow_s=2.0, clock=clock)
    limiter.reserve("j.doe", "home")
    device = limiter.release("j.doe", "home")  # the owner signed in at home once
    assert limiter.trusts(device, "J.Doe") and not limiter.trusts(device, "admin")
    verdicts = [limiter.reserve("j.doe", f"10.0.0.{i}") for i in range(8)]  # 8 addresses
    assert [v.wait_s for v in verdicts] == [0.0] * 8
    assert [v.slow_s for v in verdicts] == [0.0] * 6 + [2.0, 2.0]  # past the ceiling of 6
    assert [e[0] for v in verdicts for e in v.events] == ["auth.login_slowed"]
    assert verdicts[6].events[0][1] == {"failures_in_window": 7, "slow_s": 2.0}
    owner = limiter.reserve("j.doe", "10.0.0.99", device)
    assert (owner.wait_s, owner.slow_s) == (0.0, 0.0)
    assert limiter.release("j.doe", "10.0.0.99", device) == device  # kept, not rotated


@pytest.fixture
def clock(api_app: FastAPI) -> ManualClock:
    manual = ManualClock()
    limiter = LoginRateLimiter(5, name_ceiling=8, slow_s=0.01, clock=manual)
    api_app.state.services.login_limiter = limiter
    return manual


def test_guesses_from_elsewhere_do_not_lock_the_owner_out(
    client: TestClient,
    make_client: Callable[..., TestClient],
    make_user: MakeUser,
    db_factory: sessionmaker[Session],
    clock: ManualClock,
) -> None:
    make_user("admin", "root", PASSWORD)
    mallory = make_client(client=("10.0.0.66", 50000))
    for _ in range(5):
        assert _post_login(mallory, "root", "guess") == 401
    reply = mallory.post("/api/auth/login", json={"username": "root", "password": PASSWORD})
    assert reply.status_code == 429  # this pair is blocked, even with the right password
    assert reply.headers["Retry-After"] == "60"
    assert "try again" in reply.json()["detail"]
    assert _post_login(client, "root") == 200  # the admin at their own desk is not
    (entry,) = _audit(db_factory, "auth.login_throttled")
    assert (entry.username, entry.client) == ("root", "10.0.0.66")
    assert entry.detail == {
        "address": "10.0.0.66",
        "trusted_device": False,
        "blocked_s": 60.0,
        "strike": 1,
    }
    clock.t_s += 60.0
    assert _post_login(mallory, "root", "guess") == 401  # the block has run out


def test_a_distributed_attack_slows_new_browsers_only(
    client: TestClient,
    make_client: Callable[..., TestClient],
    make_user: MakeUser,
    db_factory: sessionmaker[Session],
    clock: ManualClock,
) -> None:
    make_user("clinician", "j.doe", PASSWORD)
    assert _post_login(client, "j.doe") == 200
    assert client.cookies.get("wheelsim_device")
    for i in range(10):  # ten addresses, two guesses each: past the name's ceiling of 8
        bot = make_client(client=(f"10.0.1.{i}", 50000))
        assert [_post_login(bot, "j.doe", "guess") for _ in range(2)] == [401, 401]
    (entry,) = _audit(db_factory, "auth.login_slowed")
    assert entry.username == "j.doe" and entry.detail["failures_in_window"] == 9
    newcomer = make_client(client=("10.0.2.1", 50000))
    assert _post_login(newcomer, "j.doe") == 200  # slowed (0.01 s here), never refused
    assert _post_login(client, "j.doe") == 200


def test_failures_per_address_are_limited(
    client: TestClient,
    make_client: Callable[..., TestClient],
    make_user: MakeUser,
    clock: ManualClock,
) -> None:
    make_user("clinician", "j.doe", PASSWORD)
    for i in range(19):
        assert _post_login(client, f"guess{i}", "x") == 401
    assert _post_login(client, "j.doe") == 200  # does not forgive the 19 failures
    assert _post_login(client, "guess19", "x") == 401
    assert _post_login(client, "j.doe") == 200  # trusted now: the address limit is not its
    stranger = make_client(cookies={"wheelsim_device": "forged"})
    assert _post_login(stranger, "j.doe") == 429  # the address has used its 20
    elsewhere = make_client(client=("10.0.0.9", 50000))
    assert _post_login(elsewhere, "j.doe") == 200
