"""``/api/live``: a WebSocket with the engine's state, decimated to ``live_rate_hz``
(50 Hz by default), and every session event as it happens.

Messages are JSON objects: ``{"type": "state", "seq", "t_s", "x_m", …, "engine_state",
"fault"}`` at the live rate (only when a new tick exists; ``session_id`` is the session being
recorded, or null) and ``{"type": "event", …}``. A stream whose login ends (sign-out, idle
logoff, a revoked token) is closed with 4401 within ``RECHECK_S``.
Authentication as for HTTP (the login cookie, or ``Authorization: Bearer``); an unsigned
connection is accepted and closed at once with code 4401 and no data. A handshake from a
page of another origin is refused (403) before the login is even read.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from typing import Any, cast

from fastapi import APIRouter, Request, WebSocket, WebSocketDisconnect

from app.db.models import ApiToken, LoginSession
from app.security.auth import Principal, resolve_principal
from app.security.ws_origin import cross_origin, refuse
from app.services.container import Services
from app.services.engine_service import fault_name, state_name

router = APIRouter(tags=["live"])
RECHECK_S = 2.0
"""How often a stream re-checks its login: a sign-out closes it within this time."""


def state_message(sample: dict[str, float]) -> dict[str, Any]:
    msg: dict[str, Any] = {"type": "state"}
    for key, value in sample.items():
        msg[key] = round(value, 6) if isinstance(value, float) else value
    msg["seq"] = int(sample["seq"])
    msg["engine_state"] = state_name(sample["state"])
    msg["fault"] = fault_name(sample["fault"])
    return msg


@router.websocket("/api/live")
async def live(ws: WebSocket) -> None:
    services: Services = ws.app.state.services
    if cross_origin(ws):
        return await refuse(ws, 403, "cross-origin WebSocket refused")
    principal = await asyncio.to_thread(_resolve, services, ws)  # a DB read: off the loop
    await ws.accept()
    if principal is None:
        await ws.close(code=4401, reason="not signed in")
        return
    bus = services.bus
    queue = bus.subscribe() if bus is not None else None
    period = 1.0 / services.settings.live_rate_hz
    last_seq = -1
    next_check = time.monotonic() + RECHECK_S
    next_send = time.monotonic()
    reader = asyncio.create_task(_drain_client(ws))
    try:
        while not reader.done():
            if time.monotonic() >= next_check:
                next_check = time.monotonic() + RECHECK_S
                if not await asyncio.to_thread(still_signed_in, services, principal):
                    await ws.close(code=4401, reason="signed out")
                    break
            engine = services.engine
            sample = engine.latest() if engine is not None else None
            if sample is not None and int(sample["seq"]) != last_seq:
                last_seq = int(sample["seq"])
                msg = state_message(sample)
                recorder = services.recorder
                msg["session_id"] = recorder.session_id if recorder is not None else None
                await ws.send_json(msg)
            while queue is not None and not queue.empty():
                await ws.send_json(queue.get_nowait())
            # Absolute deadlines (a relative sleep after each send ran at ~43 Hz, not 50);
            # far behind, skip ahead rather than burst.
            next_send += period
            delay = next_send - time.monotonic()
            if delay < -period:
                next_send = time.monotonic()
            await asyncio.sleep(max(0.0, delay))
    except (WebSocketDisconnect, RuntimeError):
        pass
    finally:
        reader.cancel()
        with contextlib.suppress(asyncio.CancelledError, Exception):
            await reader
        if queue is not None and bus is not None:
            bus.unsubscribe(queue)


def _resolve(services: Services, ws: WebSocket) -> Principal | None:
    with services.session_factory() as db:
        return resolve_principal(cast(Request, ws), db)


def still_signed_in(services: Services, principal: Principal) -> bool:
    """The stream's credential is still good: its login not ended (a sign-out, an idle
    logoff seen by an HTTP request, a deactivated user) or its token not revoked. Watching
    does not count as activity: it does not extend the login."""
    with services.session_factory() as db:
        if principal.login_session_id is not None:
            login = db.get(LoginSession, principal.login_session_id)
            return login is not None and login.ended_at is None and login.user.active
        if principal.token_id is not None:
            token = db.get(ApiToken, principal.token_id)
            return token is not None and not token.revoked and token.user.active
    return False


async def _drain_client(ws: WebSocket) -> None:
    """Read (and ignore) what the client sends, so a disconnect is noticed at once."""
    with contextlib.suppress(WebSocketDisconnect, RuntimeError):
        while True:
            await ws.receive_text()
