"""WebSockets from another site are refused on every socket.

A browser sends the login cookie with a WebSocket handshake whatever page opened it (the
SameSite rules do not cover every case, such as a sibling subdomain or an old browser), and
a WebSocket is not subject to CORS: the server itself must check ``Origin``. A handshake
without ``Origin`` is not from a browser page (a script with a bearer token) and passes.
"""

from __future__ import annotations

from urllib.parse import urlsplit

from fastapi import WebSocket
from fastapi.responses import JSONResponse


def cross_origin(ws: WebSocket) -> bool:
    """Whether a browser page of another origin opened this socket."""
    origin = ws.headers.get("origin")
    return origin is not None and urlsplit(origin).netloc != ws.headers.get("host")


async def refuse(ws: WebSocket, status_code: int, detail: str) -> None:
    """Refuse the handshake with an HTTP answer where the server can send one."""
    if "websocket.http.response" in ws.scope.get("extensions", {}):
        await ws.send_denial_response(JSONResponse({"detail": detail}, status_code))
    else:
        await ws.close(code=1008 if status_code < 500 else 1011, reason=detail)
