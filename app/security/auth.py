"""Who is asking: a browser login session (the ``wheelsim_session`` cookie) or an API token
(``Authorization: Bearer``), resolved to a :class:`Principal` for every request.

Both credentials are random (``secrets.token_urlsafe(32)``, 256 bits) and only their
SHA-256 is stored, so a copy of the database signs no one in. A login session ends at
logout, when its user is deactivated, and automatically after ``settings.idle_logoff_s``
without a request (the clinic PC may be left signed in). A request carrying an
``Authorization`` header is judged by that header alone — never by a cookie beside it —
so the CSRF rule ("cookie requests need the CSRF header", :mod:`app.security.csrf`) and
this module always agree on which credential a request used.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import secrets
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal, cast

from fastapi import Request
from sqlalchemy import CursorResult, Result, select, update
from sqlalchemy.orm import Session

from app.db.models import ApiToken, LoginSession, User, utcnow
from app.services.audit import audit
from app.settings import Settings

SESSION_COOKIE = "wheelsim_session"
CSRF_HEADER = "X-CSRF-Token"
TOUCH_INTERVAL_S = 5.0
"""``last_seen_at``/``last_used_at`` are written at most this often per session or token
(a busy page polls several times a second); idle logoff may come this much early."""


@dataclass(frozen=True)
class Principal:
    """The signed-in user of one request and the credential that proved it."""

    user: User
    via: Literal["cookie", "token"]
    login_session_id: int | None = None
    """The :class:`LoginSession` (cookie logins)."""
    token_id: int | None = None
    """The :class:`ApiToken` (bearer requests)."""
    csrf_token: str | None = None
    """The login session's CSRF token, which its state-changing requests must echo."""


def token_sha256(token: str) -> str:
    return hashlib.sha256(token.encode("utf-8")).hexdigest()


def new_secret() -> str:
    """A fresh credential: 32 random bytes, URL-safe base64 (43 characters)."""
    return secrets.token_urlsafe(32)


def settings_of(request: Request) -> Settings:
    settings: Settings = request.app.state.services.settings
    return settings


def bearer_token(headers: Mapping[str, str]) -> str | None:
    """The token of an ``Authorization: Bearer <token>`` header; None for any other form."""
    value = headers.get("authorization", "")
    scheme, _, token = value.partition(" ")
    token = token.strip()
    if scheme.lower() != "bearer" or not token:
        return None
    return token


def _rowcount(result: Result[Any]) -> int:
    # An UPDATE's result is a CursorResult, which has the count; the base type does not say.
    return int(cast(CursorResult[Any], result).rowcount)


# ---------------------------------------------------------------- login sessions


def find_login_session(db: Session, token: str) -> LoginSession | None:
    """The open (not ended) login session whose cookie is ``token``."""
    return db.scalar(
        select(LoginSession).where(
            LoginSession.token_sha256 == token_sha256(token), LoginSession.ended_at.is_(None)
        )
    )


def is_idle(login: LoginSession, idle_logoff_s: float, now: dt.datetime) -> bool:
    return (now - login.last_seen_at).total_seconds() > idle_logoff_s


def live_csrf_token(db: Session, token: str, idle_logoff_s: float) -> str | None:
    """The CSRF token of the live login session ``token`` (open, not idle, user active);
    None when the cookie signs no one in. Reads only (the CSRF middleware's question)."""
    login = find_login_session(db, token)
    if login is None or not login.user.active or is_idle(login, idle_logoff_s, utcnow()):
        return None
    return login.csrf_token


def create_login_session(db: Session, user: User) -> tuple[LoginSession, str]:
    """Open a login session for ``user``; returns it and the cookie value (the caller
    commits). The cookie value exists only in this return value and the browser."""
    token = new_secret()
    login = LoginSession(
        token_sha256=token_sha256(token), csrf_token=new_secret(), user_id=user.id, user=user
    )
    db.add(login)
    db.flush()
    return login, token


def end_login_session(db: Session, login: LoginSession, *, signed_out: bool = False) -> None:
    """Close one login session (the caller commits).

    ``signed_out``: ended on purpose (sign-out, a new login in the same browser, an admin),
    not by the idle logoff; its CSRF token is wiped, which also ends the E-STOP grace
    (``app.api.routes.control``) that only an idle screen beside the rig needs."""
    if login.ended_at is None:
        login.ended_at = utcnow()
    if signed_out:
        login.csrf_token = ""


def end_user_sessions(db: Session, user_id: int, keep_id: int | None = None) -> int:
    """Close every open login session of a user but ``keep_id``; returns how many."""
    query = update(LoginSession).where(
        LoginSession.user_id == user_id, LoginSession.ended_at.is_(None)
    )
    if keep_id is not None:
        query = query.where(LoginSession.id != keep_id)
    result = db.execute(query.values(ended_at=utcnow(), csrf_token=""))  # no E-STOP grace
    return _rowcount(result)


def _from_cookie(request: Request, db: Session, token: str, now: dt.datetime) -> Principal | None:
    login = find_login_session(db, token)
    if login is None:
        return None
    user = login.user
    if not user.active:
        end_login_session(db, login)
        db.commit()
        return None
    if is_idle(login, settings_of(request).idle_logoff_s, now):
        end_login_session(db, login)
        audit(db, user, "auth.idle_logoff", "login_session", login.id, request=request)
        db.commit()
        return None
    if (now - login.last_seen_at).total_seconds() >= TOUCH_INTERVAL_S:
        login.last_seen_at = now
        db.commit()
    return Principal(
        user=user, via="cookie", login_session_id=login.id, csrf_token=login.csrf_token
    )


# ---------------------------------------------------------------- API tokens


def create_api_token(db: Session, user: User, name: str) -> tuple[ApiToken, str]:
    """Issue a bearer token for ``user``; returns it and the token text (shown once; the
    caller commits)."""
    token = new_secret()
    row = ApiToken(name=name, token_sha256=token_sha256(token), user_id=user.id, user=user)
    db.add(row)
    db.flush()
    return row, token


def revoke_user_tokens(db: Session, user_id: int) -> int:
    """Revoke every token of a user; returns how many were still valid."""
    result = db.execute(
        update(ApiToken)
        .where(ApiToken.user_id == user_id, ApiToken.revoked.is_(False))
        .values(revoked=True)
    )
    return _rowcount(result)


def _from_bearer(db: Session, token: str | None, now: dt.datetime) -> Principal | None:
    if token is None:
        return None
    row = db.scalar(select(ApiToken).where(ApiToken.token_sha256 == token_sha256(token)))
    if row is None or row.revoked or not row.user.active:
        return None
    if row.last_used_at is None or (now - row.last_used_at).total_seconds() >= TOUCH_INTERVAL_S:
        row.last_used_at = now
        db.commit()
    return Principal(user=row.user, via="token", token_id=row.id)


# ---------------------------------------------------------------- per request


def resolve_principal(request: Request, db: Session) -> Principal | None:
    """The request's signed-in user, or None (no credential, or one that signs no one in).

    An ``Authorization`` header decides alone (see the module docstring). A cookie session
    idle for longer than ``idle_logoff_s`` is ended here, and audited, on its next use.
    """
    now = utcnow()
    if "authorization" in request.headers:
        return _from_bearer(db, bearer_token(request.headers), now)
    token = request.cookies.get(SESSION_COOKIE)
    if token:
        return _from_cookie(request, db, token, now)
    return None
