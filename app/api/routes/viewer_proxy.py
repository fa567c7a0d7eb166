"""``/viewer/``: the 3-D view behind the login, and ``POST /api/sessions/{id}/replay``.

The viser server listens on loopback only and has no login of its own, so the browser
reaches it through here: every HTTP request under ``/viewer/`` (its client is one
``index.html``) and its WebSocket, each only for a signed-in user (the login cookie, which
the browser sends for the iframe and for the WebSocket alike; or a bearer token).

Where the WebSocket lands: viser's client connects to its own page's URL with the scheme
swapped, the query dropped and one trailing slash cut, so the page ``/viewer/`` opens
``ws://…/viewer`` (and ``/viewer/index.html`` opens ``ws://…/viewer/index.html``). Both
``/viewer`` and everything below it accept a WebSocket; viser itself ignores the path. Its
client offers the subprotocol ``viser-v<version>``: the proxy connects upstream offering
the same, accepts the browser with the one viser chose, and relays binary and text frames
both ways until either side closes (its close code is passed on: viser refuses a client
of another version with 1002); a sign-out closes it with 4401 within ``RECHECK_S``, as
``/api/live``. A WebSocket from another origin is refused (the cookie is SameSite=Strict
already; this also covers a bearer token pasted into a hostile page).

The live page embeds the view from ``GET /api/viewer/embed``: by default (``viewer_origin``
``auto``) from the *other* loopback name — ``localhost`` for a page on ``127.0.0.1`` and
the reverse — so the frame is another site, which Chromium renders in its own process;
with no GPU that is what keeps the page's plots smooth (README, *Dashboard*). That frame
has no cookies: it signs in with a ticket in its path, ``/viewer/t/<ticket>/…``
(:mod:`app.security.viewer_ticket`), for HTTP and WebSocket alike. Its page gets a few
lines that pass the Escape key to the live page (``postMessage``), so the E-STOP key works
with the keyboard focus in the view, as it does in a same-origin frame.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import re
import threading
from collections.abc import Callable
from typing import Annotated, Any, cast

import httpx
from fastapi import APIRouter, HTTPException, Query, Request, WebSocket, status
from fastapi.responses import JSONResponse, RedirectResponse, Response
from pydantic import BaseModel, Field
from starlette.concurrency import run_in_threadpool
from starlette.requests import HTTPConnection
from websockets.asyncio.client import ClientConnection, connect
from websockets.exceptions import ConnectionClosed, InvalidHandshake
from websockets.typing import Subprotocol

from app.api.deps import CurrentUser, PrincipalDep, ServicesDep
from app.api.routes.live import RECHECK_S, still_signed_in
from app.schemas.common import PathId
from app.security.auth import Principal, resolve_principal
from app.security.viewer_ticket import ViewerTickets
from app.security.ws_origin import cross_origin, refuse
from app.services.container import Services

router = APIRouter()

PREFIX = "/viewer"
UPSTREAM_TIMEOUT_S = 10.0
PASSED_HEADERS = ("content-type", "content-encoding", "content-length", "last-modified")
MAX_ID = 2**53 - 1


class ViewerError(BaseModel):
    detail: str = Field(examples=["session 42 not found"])


class ReplayStarted(BaseModel):
    """The replay now playing in the 3-D view (for every viewer)."""

    session_id: int
    samples: int = Field(description="telemetry samples played (decimated to the frame rate)")
    duration_s: float = Field(description="session time covered [s]")
    speed: float = Field(description="playback speed [×]")


TICKET_PREFIX = "t/"
# Added to the view's page when it is served under a ticket (another site): the Escape key
# inside the frame reaches the live page's E-STOP, as a same-origin frame's does directly.
ESTOP_BRIDGE = (
    b"<script>addEventListener('keydown',function(e){if(e.key==='Escape'&&!e.repeat)"
    b"{parent.postMessage({type:'wheelsim-estop-key'},'*');}},true);</script>"
)
# And the frame caps itself, as the live page caps a same-origin frame: in its own process
# it no longer blocks the page's thread, but without a GPU every frame it draws is still
# software WebGL in the browser's one GPU process, which composites the page's frames too.
# The live page lowers or raises that cap by message, from how smoothly its plots run
# (``ViewCapGovernor`` in static/js/frame-cap.js).
SOFTWARE_VIEW_HZ = 4
FRAME_CAP = (
    b'<script type="module">import{acceptCapFromParent,capAnimationFrames,isSoftwareRenderer,'
    b'webglRenderer}from"/ui/js/frame-cap.js";if(isSoftwareRenderer(webglRenderer()))'
    b"{capAnimationFrames(window,%d);acceptCapFromParent(window);}</script>" % SOFTWARE_VIEW_HZ
)


_TICKETS_LOCK = threading.Lock()


def tickets(services: Services) -> ViewerTickets:
    """The app's one ticket key (made on first use; a lock, because the first check runs
    in a worker thread and the first mint on the event loop)."""
    with _TICKETS_LOCK:
        found = services.extras.get("viewer_tickets")
        if not isinstance(found, ViewerTickets):
            found = services.extras["viewer_tickets"] = ViewerTickets()
        return found


TICKET_IN_PATH = re.compile(r"(/viewer/t/)[^/\s?]+")


class RedactTickets(logging.Filter):
    """Hide tickets in uvicorn's access log: a logged one is worth a live login."""

    def filter(self, record: logging.LogRecord) -> bool:
        if isinstance(record.args, tuple):
            record.args = tuple(
                TICKET_IN_PATH.sub(r"\1…", a) if isinstance(a, str) else a for a in record.args
            )
        return True


def _split_ticket(path: str) -> tuple[str | None, str]:
    """``t/<ticket>/rest`` → (ticket, rest); any other path → (None, path)."""
    if not path.startswith(TICKET_PREFIX):
        return None, path
    ticket, _, rest = path[len(TICKET_PREFIX) :].partition("/")
    return ticket, rest


def _principal(
    conn: HTTPConnection, services: Services, ticket: str | None = None
) -> Principal | None:
    with services.session_factory() as db:
        if ticket is not None:
            idle_s = services.settings.idle_logoff_s
            return tickets(services).resolve(db, ticket, idle_s)
        return resolve_principal(cast(Request, conn), db)


def _upstream_port(services: Services) -> int | None:
    viewer = services.viewer
    return int(viewer.port) if viewer is not None else None


# -- HTTP ---------------------------------------------------------------------------------
@router.get(PREFIX, include_in_schema=False)
async def viewer_root(request: Request) -> Response:
    query = request.url.query
    return RedirectResponse(f"{PREFIX}/" + (f"?{query}" if query else ""), status_code=307)


@router.api_route(f"{PREFIX}/{{path:path}}", methods=["GET", "HEAD"], include_in_schema=False)
async def viewer_http(request: Request, path: str) -> Response:
    services: Services = request.app.state.services
    ticket, path = _split_ticket(path)
    if await run_in_threadpool(_principal, request, services, ticket) is None:
        if ticket is not None:
            return JSONResponse({"detail": "this 3-D view link has expired"}, 401)
        if "text/html" in request.headers.get("accept", ""):
            return RedirectResponse("/", status_code=303)  # the sign-in page
        return JSONResponse({"detail": "not signed in"}, 401, {"WWW-Authenticate": "Bearer"})
    port = _upstream_port(services)
    if port is None:
        return JSONResponse({"detail": "the 3-D view is not running"}, 503)
    page = ticket is not None and path in ("", "index.html")
    encoding = "identity" if page else request.headers.get("accept-encoding", "identity")
    headers = {"accept-encoding": encoding}
    url = f"http://127.0.0.1:{port}/{path}"  # always GET: viser's server answers no HEAD
    try:
        async with httpx.AsyncClient(timeout=UPSTREAM_TIMEOUT_S) as http:
            upstream = await http.send(
                http.build_request("GET", url, params=request.query_params, headers=headers),
                stream=True,
            )
            body = b"".join([chunk async for chunk in upstream.aiter_raw()])  # as sent: gzip
            await upstream.aclose()
    except httpx.HTTPError as exc:
        return JSONResponse({"detail": f"the 3-D view did not answer: {exc}"}, 502)
    passed = {k: v for k, v in upstream.headers.items() if k.lower() in PASSED_HEADERS}
    passed["cache-control"] = "private, no-cache"
    if page and upstream.status_code == 200 and b"</head>" in body:
        body = body.replace(b"</head>", ESTOP_BRIDGE + FRAME_CAP + b"</head>", 1)
        passed.pop("content-length", None)
        passed.pop("content-encoding", None)
    return Response(body, upstream.status_code, passed)


# -- WebSocket ------------------------------------------------------------------------------
@router.websocket(PREFIX)
@router.websocket(f"{PREFIX}/{{path:path}}")
async def viewer_ws(ws: WebSocket) -> None:
    services: Services = ws.app.state.services
    if cross_origin(ws):
        return await refuse(ws, 403, "cross-origin WebSocket refused")
    ticket, _ = _split_ticket(str(ws.path_params.get("path", "")))
    principal = await run_in_threadpool(_principal, ws, services, ticket)
    if principal is None:
        return await refuse(ws, 401, "not signed in")
    port = _upstream_port(services)
    if port is None:
        return await refuse(ws, 503, "the 3-D view is not running")
    offered = [Subprotocol(p) for p in ws.scope.get("subprotocols", [])]
    try:
        upstream = await connect(
            f"ws://127.0.0.1:{port}/",
            subprotocols=offered or None,
            max_size=None,  # viser's first message carries the terrain mesh
            compression=None,  # as viser's own server: deflate costs more than it saves
            open_timeout=UPSTREAM_TIMEOUT_S,
        )
    except (OSError, TimeoutError, InvalidHandshake) as exc:
        return await refuse(ws, 502, f"the 3-D view did not answer: {exc}")
    async with upstream:
        await ws.accept(subprotocol=upstream.subprotocol)
        await _relay(ws, upstream, lambda: still_signed_in(services, principal))


async def _relay(ws: WebSocket, upstream: ClientConnection, signed_in: Callable[[], bool]) -> None:
    async def to_upstream() -> None:
        while True:
            message = await ws.receive()
            if message["type"] == "websocket.disconnect":
                return
            data = message.get("bytes")
            await upstream.send(data if data is not None else message.get("text", ""))

    async def to_browser() -> None:
        with contextlib.suppress(ConnectionClosed):
            async for data in upstream:
                if isinstance(data, bytes):
                    await ws.send_bytes(data)
                else:
                    await ws.send_text(data)

    async def login_lasts() -> None:  # as /api/live: a sign-out closes it within RECHECK_S
        while await run_in_threadpool(signed_in):
            await asyncio.sleep(RECHECK_S)

    tasks = [asyncio.create_task(f()) for f in (to_upstream, to_browser, login_lasts)]
    try:
        done, _ = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for task in tasks:
            task.cancel()
        for task in tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
    code, reason = upstream.close_code or 1000, upstream.close_reason or ""
    if tasks[2] in done:
        code, reason = 4401, "signed out"
    if tasks[0] not in done:  # viser closed, or the login ended: tell the browser why
        with contextlib.suppress(Exception):
            await ws.close(code=code if code != 1006 else 1011, reason=reason)


# -- the embedded view's address ----------------------------------------------------------
class ViewerEmbed(BaseModel):
    """Where the live page loads its embedded 3-D view from."""

    url: str = Field(description="the frame's address: absolute when on another site")
    cross_site: bool = Field(description="served from another site (its own browser process)")


LOOPBACK_TWIN = {"127.0.0.1": "localhost", "localhost": "127.0.0.1"}


def embed_origin(setting: str, scheme: str, host_header: str) -> str | None:
    """The origin to embed the view from, or None for the page's own (same-origin).

    ``setting`` is ``viewer_origin``: ``same``, ``auto`` (the other loopback name when the
    page is on one: another site, nothing to configure), or an origin such as
    ``https://view.clinic.example`` (a second name for this same app, for a deployment).
    """
    if setting == "same":
        return None
    if setting != "auto":
        return setting
    host, sep, port = host_header.rpartition(":")
    if not sep or not port.isdigit():
        host, port = host_header, ""
    twin = LOOPBACK_TWIN.get(host.lower())
    if twin is None:
        return None
    return f"{scheme}://{twin}" + (f":{port}" if port else "")


@router.get("/api/viewer/embed", tags=["viewer"], response_model=ViewerEmbed)
async def viewer_embed(
    request: Request, principal: PrincipalDep, services: ServicesDep
) -> ViewerEmbed:
    """The embedded 3-D view's URL for this login: on another site with a ticket (see the
    module docstring), or ``/viewer/`` on this one (``viewer_origin`` = ``same``)."""
    origin = embed_origin(
        services.settings.viewer_origin, request.url.scheme, request.headers.get("host", "")
    )
    if origin is None:
        return ViewerEmbed(url=f"{PREFIX}/", cross_site=False)
    ticket = tickets(services).mint(principal)
    return ViewerEmbed(url=f"{origin}{PREFIX}/{TICKET_PREFIX}{ticket}/", cross_site=True)


# -- replay ---------------------------------------------------------------------------------
def _error(description: str) -> dict[str, Any]:
    return {"model": ViewerError, "description": description}


@router.post(
    "/api/sessions/{session_id}/replay",
    tags=["sessions"],
    response_model=ReplayStarted,
    responses={
        401: _error("not signed in (or signed off after inactivity)"),
        403: _error("a cookie request lacks its X-CSRF-Token"),
        404: _error("no such session"),
        409: _error("a session is live, nothing was recorded, or the 3-D view is off"),
    },
)
async def replay_session(
    session_id: PathId,
    _user: CurrentUser,
    services: ServicesDep,
    speed: Annotated[float, Query(ge=0.1, le=16.0, description="playback speed [×]")] = 1.0,
) -> ReplayStarted:
    """Play a finished session in the 3-D view from its stored telemetry, for everyone
    watching (any signed-in user: it changes only the view). 409 while a session is live."""
    viewer = services.viewer
    if viewer is None:
        exists = await run_in_threadpool(_session_exists, services, session_id)
        if not exists:
            raise HTTPException(status.HTTP_404_NOT_FOUND, f"session {session_id} not found")
        raise HTTPException(status.HTTP_409_CONFLICT, "the 3-D view is off (--no-viewer)")
    from app.services.viewer import ReplayRefused  # viser is imported only with the view on

    try:
        track = await run_in_threadpool(viewer.replay, session_id, speed)
    except LookupError as exc:
        raise HTTPException(status.HTTP_404_NOT_FOUND, str(exc)) from None
    except ReplayRefused as exc:
        raise HTTPException(status.HTTP_409_CONFLICT, str(exc)) from None
    return ReplayStarted(
        session_id=session_id,
        samples=len(track.columns["t_s"]),
        duration_s=round(track.duration_s, 3),
        speed=track.speed,
    )


def _session_exists(services: Services, session_id: int) -> bool:
    from app.db.models import TrainingSession

    with services.session_factory() as db:
        return db.get(TrainingSession, session_id) is not None
