"""Signing in and out, who am I, and the user's own API tokens (``/api/auth``, ``/api/me``).

The login sets the ``wheelsim_session`` cookie (HttpOnly, SameSite=Strict, Path=/, Secure
over HTTPS) and answers with the CSRF token the page must echo in ``X-CSRF-Token``. A wrong
password and an unknown user get the same 401 after the same argon2 work. Failed logins are
throttled per client and user name with backoff and per client address (429 with
``Retry-After``); a name under a distributed attack is slowed, never locked, and the browser
that signed in before (the ``wheelsim_device`` cookie) is not slowed at all
(``app/security/ratelimit.py``). Every change (login, failed login, throttling, logout, token
issued or revoked) is audited.
"""

from __future__ import annotations

import asyncio
from typing import Any

from fastapi import APIRouter, Depends, HTTPException, Request, Response, status
from fastapi.concurrency import run_in_threadpool
from sqlalchemy import select

from app.api.deps import DbDep, PrincipalDep, ServicesDep
from app.db.models import ApiToken, LoginSession, User
from app.schemas.common import PathId, errors
from app.schemas.user import (
    ApiTokenCreate,
    ApiTokenCreated,
    ApiTokenPublic,
    LoginReply,
    LoginRequest,
    MeReply,
    UserPublic,
)
from app.security.auth import (
    SESSION_COOKIE,
    create_api_token,
    create_login_session,
    end_login_session,
    find_login_session,
    resolve_principal,
)
from app.security.csrf import require_json
from app.security.passwords import hash_password, needs_rehash, verify_or_dummy
from app.security.ratelimit import Admission, LoginRateLimiter, retry_after_header
from app.services.audit import audit, client_of
from app.services.container import Services

router = APIRouter(prefix="/api", tags=["auth"])

INVALID_LOGIN = "invalid user name or password"
NOT_SIGNED_IN = "not signed in (or signed off after inactivity)"
DEVICE_COOKIE = "wheelsim_device"
"""Set at each successful login: the browser the login throttle trusts for that name."""
DEVICE_COOKIE_MAX_AGE_S = 365 * 24 * 3600


def _detail(text: str) -> dict[str, Any]:
    return {"description": text, "content": {"application/json": {"example": {"detail": text}}}}


def _cookie_flags(request: Request, services: Services) -> dict[str, Any]:
    secure = services.settings.secure_cookies
    if secure is None:
        secure = request.url.scheme == "https"
    return {"path": "/", "httponly": True, "samesite": "strict", "secure": secure}


def _limiter(services: Services) -> LoginRateLimiter:
    limiter = services.login_limiter
    if not isinstance(limiter, LoginRateLimiter):
        # Fail closed: an app built without a limiter must not take unlimited guesses.
        raise RuntimeError("app.state.services.login_limiter is not a LoginRateLimiter")
    return limiter


def _audit_throttle(db: Any, username: str, admission: Admission, request: Request) -> None:
    for action, detail in admission.events:
        audit(db, None, action, "user", "", detail, request, username=username)
    db.commit()


def _check_password(
    body: LoginRequest,
    request: Request,
    response: Response,
    db: Any,
    services: Services,
    limiter: LoginRateLimiter,
) -> LoginReply:
    address = client_of(request)
    user = db.scalar(select(User).where(User.username == body.username))
    password_ok = verify_or_dummy(user.password_hash if user is not None else None, body.password)
    if user is None or not password_ok or not user.active:
        reason = (
            "unknown user"
            if user is None
            else ("wrong password" if not password_ok else "account deactivated")
        )
        audit(
            db,
            user,
            "auth.login_failed",
            "user",
            user.id if user is not None else "",
            {"reason": reason},
            request,
            username=body.username,
        )
        db.commit()
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, INVALID_LOGIN)
    device = limiter.release(body.username, address, request.cookies.get(DEVICE_COOKIE))
    if needs_rehash(user.password_hash):
        user.password_hash = hash_password(body.password)
    # A browser holds one session: the one its old cookie named (if any) ends here.
    old_token = request.cookies.get(SESSION_COOKIE)
    previous = find_login_session(db, old_token) if old_token else None
    if previous is not None:
        end_login_session(db, previous, signed_out=True)
    session, token = create_login_session(db, user)
    audit(db, user, "auth.login", "login_session", session.id, request=request)
    db.commit()
    flags = _cookie_flags(request, services)
    response.set_cookie(SESSION_COOKIE, token, **flags)
    flags |= {"path": "/api/auth", "max_age": DEVICE_COOKIE_MAX_AGE_S}
    response.set_cookie(DEVICE_COOKIE, device, **flags)
    return LoginReply(
        user=UserPublic.model_validate(user),
        csrf_token=session.csrf_token,
        idle_logoff_s=services.settings.idle_logoff_s,
    )


@router.post(
    "/auth/login",
    dependencies=[Depends(require_json)],
    responses={
        **errors(400),
        401: _detail(INVALID_LOGIN),
        415: _detail("send the request body as JSON (Content-Type: application/json)"),
        429: _detail("too many failed logins: try again in 42 s"),
    },
)
async def login(
    body: LoginRequest, request: Request, response: Response, db: DbDep, services: ServicesDep
) -> LoginReply:
    """Sign in: sets the session cookie and returns the CSRF token.

    Failed logins are throttled per client and user name (with backoff) and per address;
    a name under a distributed attack is slowed, not locked, for clients it does not trust
    (docs/security.md)."""
    limiter = _limiter(services)
    device = request.cookies.get(DEVICE_COOKIE)
    admission = limiter.reserve(body.username, client_of(request), device)
    if admission.events:
        await run_in_threadpool(_audit_throttle, db, body.username, admission, request)
    if admission.wait_s > 0.0:
        retry = retry_after_header(admission.wait_s)
        raise HTTPException(
            status.HTTP_429_TOO_MANY_REQUESTS,
            f"too many failed logins: try again in {retry} s",
            headers={"Retry-After": retry},
        )
    if admission.slow_s > 0.0:
        await asyncio.sleep(admission.slow_s)  # holds no worker thread while it waits
    # The argon2 check and the database work run on a worker thread, off the event loop.
    return await run_in_threadpool(_check_password, body, request, response, db, services, limiter)


@router.post("/auth/logout", status_code=status.HTTP_204_NO_CONTENT)
def logout(request: Request, response: Response, db: DbDep, services: ServicesDep) -> None:
    """End this browser's login session and clear its cookie (harmless when signed out).

    API tokens are not touched: revoke one with ``DELETE /api/auth/tokens/{id}``.
    """
    principal = resolve_principal(request, db)
    if principal is not None and principal.login_session_id is not None:
        session = db.get(LoginSession, principal.login_session_id)
        if session is not None:
            end_login_session(db, session, signed_out=True)
            audit(db, principal.user, "auth.logout", "login_session", session.id, request=request)
            db.commit()
    response.delete_cookie(SESSION_COOKIE, **_cookie_flags(request, services))


@router.get("/me", responses={401: _detail(NOT_SIGNED_IN)})
def me(principal: PrincipalDep, services: ServicesDep) -> MeReply:
    """The signed-in user and, for cookie logins, the CSRF token (a reloaded page needs it)."""
    return MeReply(
        user=UserPublic.model_validate(principal.user),
        via=principal.via,
        csrf_token=principal.csrf_token,
        idle_logoff_s=services.settings.idle_logoff_s,
    )


@router.post(
    "/auth/tokens",
    status_code=status.HTTP_201_CREATED,
    responses={
        **errors(400),
        401: _detail(NOT_SIGNED_IN),
        403: _detail("API tokens are issued to a signed-in browser session"),
    },
)
def create_token(
    body: ApiTokenCreate, principal: PrincipalDep, request: Request, db: DbDep
) -> ApiTokenCreated:
    """Issue a bearer token acting as yourself (with your role); the token is shown once.

    Only a cookie login may do this: a leaked token must not be able to mint successors
    that outlive its revocation.
    """
    if principal.via != "cookie":
        raise HTTPException(
            status.HTTP_403_FORBIDDEN, "API tokens are issued to a signed-in browser session"
        )
    row, token = create_api_token(db, principal.user, body.name)
    audit(db, principal.user, "auth.token_create", "api_token", row.id, {"name": row.name}, request)
    db.commit()
    return ApiTokenCreated(id=row.id, name=row.name, created_at=row.created_at, token=token)


@router.get("/auth/tokens", responses={401: _detail(NOT_SIGNED_IN)})
def list_tokens(principal: PrincipalDep, db: DbDep) -> list[ApiTokenPublic]:
    """Your own tokens, revoked ones included (never the token text)."""
    rows = db.scalars(
        select(ApiToken).where(ApiToken.user_id == principal.user.id).order_by(ApiToken.id)
    )
    return [ApiTokenPublic.model_validate(row) for row in rows]


@router.delete(
    "/auth/tokens/{token_id}",
    status_code=status.HTTP_204_NO_CONTENT,
    responses={401: _detail(NOT_SIGNED_IN), 404: _detail("no API token 7")},
)
def revoke_token(
    token_id: PathId,
    principal: PrincipalDep,
    request: Request,
    db: DbDep,
) -> None:
    """Revoke one of your tokens (at once: its next request is a 401)."""
    row = db.get(ApiToken, token_id)
    if row is None or row.user_id != principal.user.id:
        # Someone else's token is "not found" too: ids do not confirm what exists.
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no API token {token_id}")
    if not row.revoked:
        row.revoked = True
        audit(
            db,
            principal.user,
            "auth.token_revoke",
            "api_token",
            row.id,
            {"name": row.name},
            request,
        )
        db.commit()
