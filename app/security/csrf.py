"""Cross-site request forgery defences, for every state-changing route of the app.

A browser attaches the login cookie to any request to this origin, including one a
hostile page makes it send. So a ``POST``/``PUT``/``PATCH``/``DELETE`` that a live login
cookie would authenticate must also carry ``X-CSRF-Token`` equal to that login session's
CSRF token — which only our own page can know (the login reply and ``GET /api/me`` give it;
another origin cannot read those). :class:`CSRFMiddleware` checks this before any route
runs, so routes added later are covered with no work of their own. Requests with an
``Authorization`` header are left alone: they are authenticated by that header only
(:func:`app.security.auth.resolve_principal`), which no page can make a browser send to
another origin without a CORS preflight we never grant.

The login itself has no session yet. It is protected by :func:`require_json` (a cross-site
HTML form can only send ``application/x-www-form-urlencoded``, ``multipart/form-data`` or
``text/plain``) and by the cookie being ``SameSite=Strict``. WebSocket handshakes are
``GET``s and pass through.
"""

from __future__ import annotations

import hmac
from collections.abc import Collection

import anyio.to_thread
from fastapi import HTTPException, Request, status
from starlette.datastructures import Headers
from starlette.requests import cookie_parser
from starlette.responses import JSONResponse
from starlette.types import ASGIApp, Receive, Scope, Send

from app.security.auth import CSRF_HEADER, SESSION_COOKIE, live_csrf_token
from app.services.container import Services

UNSAFE_METHODS = frozenset({"POST", "PUT", "PATCH", "DELETE"})
LOGIN_PATH = "/api/auth/login"
CSRF_FAILED = (
    f"missing or wrong {CSRF_HEADER} header: requests signed in by the session cookie must "
    "send the csrf_token given by the login reply or by GET /api/me"
)


class CSRFMiddleware:
    """Pure ASGI middleware: ``app.add_middleware(CSRFMiddleware)``.

    It reads ``app.state.services`` (``session_factory``, ``settings``) of the app it is
    mounted in, so it must be added with ``add_middleware`` (which runs it inside the app),
    not wrapped around the app from outside. ``exempt_paths`` are not checked (the login,
    which :func:`require_json` guards instead, and whose caller may hold a stale cookie).
    """

    def __init__(self, app: ASGIApp, exempt_paths: Collection[str] = (LOGIN_PATH,)) -> None:
        self.app = app
        self.exempt_paths = frozenset(exempt_paths)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "http" and scope["method"] in UNSAFE_METHODS:
            refusal = await self._refusal(scope)
            if refusal is not None:
                await refusal(scope, receive, send)
                return
        await self.app(scope, receive, send)

    async def _refusal(self, scope: Scope) -> JSONResponse | None:
        root = scope.get("root_path", "")
        path: str = scope["path"]
        if root and path.startswith(root):
            path = path[len(root) :]
        if path in self.exempt_paths:
            return None
        headers = Headers(scope=scope)
        if "authorization" in headers:
            return None
        token = cookie_parser(headers.get("cookie", "")).get(SESSION_COOKIE)
        if not token:
            return None  # no ambient credential: the route's own auth decides
        services: Services = scope["app"].state.services
        expected = await anyio.to_thread.run_sync(_expected_csrf, services, token)
        if expected is None:
            return None  # a dead cookie signs no one in: the route answers 401 if it must
        sent = headers.get(CSRF_HEADER, "")
        if hmac.compare_digest(sent.encode("utf-8"), expected.encode("utf-8")):
            return None
        return JSONResponse({"detail": CSRF_FAILED}, status_code=status.HTTP_403_FORBIDDEN)


def _expected_csrf(services: Services, token: str) -> str | None:
    with services.session_factory() as db:
        return live_csrf_token(db, token, services.settings.idle_logoff_s)


def require_json(request: Request) -> None:
    """FastAPI dependency: refuse (415) a body that is not ``application/json``.

    For routes without a session to check (the login): a cross-site form cannot send JSON.
    """
    media_type = request.headers.get("content-type", "").split(";", 1)[0].strip().lower()
    if media_type != "application/json":
        raise HTTPException(
            status.HTTP_415_UNSUPPORTED_MEDIA_TYPE,
            "send the request body as JSON (Content-Type: application/json)",
        )
