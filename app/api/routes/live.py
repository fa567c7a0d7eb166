"""``/api/live``: a WebSocket with the engine's state, decimated to ``live_rate_hz``
(50 Hz by default), and every session event as it happens.

Messages are JSON objects: ``{"type": "state", "seq", "t_s", "x_m", …, "engine_state",
"fault"}`` at the live rate (only when a new tick exists) and ``{"type": "event", …}``.
Authentication as for HTTP (the login cookie, or ``Authorization: Bearer``); an unsigned
connection is accepted and closed at once with code 4401 and no data.
"""

from __future__ import annotations

import asyncio
import contextlib
from typing import Any, cast

from fastapi import APIRouter, Request, WebSocket, WebSocketDisconnect

from app.security.auth import resolve_principal
from app.services.container import Services
from app.services.engine_service import fault_name, state_name

router = APIRouter(tags=["live"])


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
    with services.session_factory() as db:
        principal = resolve_principal(cast(Request, ws), db)
    await ws.accept()
    if principal is None:
        await ws.close(code=4401, reason="not signed in")
        return
    bus = services.bus
    queue = bus.subscribe() if bus is not None else None
    period = 1.0 / services.settings.live_rate_hz
    last_seq = -1
    reader = asyncio.create_task(_drain_client(ws))
    try:
        while not reader.done():
            engine = services.engine
            sample = engine.latest() if engine is not None else None
            if sample is not None and int(sample["seq"]) != last_seq:
                last_seq = int(sample["seq"])
                await ws.send_json(state_message(sample))
            while queue is not None and not queue.empty():
                await ws.send_json(queue.get_nowait())
            await asyncio.sleep(period)
    except (WebSocketDisconnect, RuntimeError):
        pass
    finally:
        reader.cancel()
        with contextlib.suppress(asyncio.CancelledError, Exception):
            await reader
        if queue is not None and bus is not None:
            bus.unsubscribe(queue)


async def _drain_client(ws: WebSocket) -> None:
    """Read (and ignore) what the client sends, so a disconnect is noticed at once."""
    with contextlib.suppress(WebSocketDisconnect, RuntimeError):
        while True:
            await ws.receive_text()
