"""Request body limits: a large body is refused with 413 before it is read, or as soon as it
grows past its limit while it streams in.

One unauthenticated 256 MiB JSON body to ``/api/auth/login`` made the server use 1.3 GB and
block its event loop for ~5 s while it was parsed: long enough to look hung to the engine's
heartbeat agent (docs/safety.md). Nothing in the clinic API needs more than a few kB, except
scenario and rider files (:data:`LARGE_BODY_PATHS`). The check is pure ASGI, ahead of every
route: a declared ``Content-Length`` over the limit is answered at once, and a chunked body
is counted as it arrives and cut off at the limit, so the memory a request can hold is
bounded by its limit whatever the client claims.
"""

from __future__ import annotations

import json

from starlette.types import ASGIApp, Message, Receive, Scope, Send

DEFAULT_LIMIT_BYTES = 1 << 20
"""1 MiB: any JSON form of the API is far smaller (a patient with wheelchairs ~1 kB)."""
LARGE_LIMIT_BYTES = 16 << 20
"""16 MiB: a scenario file with its terrain, a rider file."""
LARGE_BODY_PATHS = ("/api/scenarios", "/api/riders")
"""Path prefixes whose bodies may be up to :data:`LARGE_LIMIT_BYTES`."""


def limit_for(path: str) -> int:
    """The body limit of ``path`` [bytes]."""
    large = any(path == p or path.startswith(p + "/") for p in LARGE_BODY_PATHS)
    return LARGE_LIMIT_BYTES if large else DEFAULT_LIMIT_BYTES


def _body(limit: int) -> bytes:
    return json.dumps(
        {"detail": f"request body too large: the limit here is {limit} bytes"}
    ).encode()


async def _refuse(send: Send, limit: int) -> None:
    body = _body(limit)
    await send(
        {
            "type": "http.response.start",
            "status": 413,
            "headers": [
                (b"content-type", b"application/json"),
                (b"content-length", str(len(body)).encode()),
                (b"connection", b"close"),
            ],
        }
    )
    await send({"type": "http.response.body", "body": body})


class BodyLimitMiddleware:
    """Refuses bodies over :func:`limit_for` their path with 413 (see the module)."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        limit = limit_for(scope.get("path", ""))
        for name, value in scope.get("headers", ()):
            if name == b"content-length":
                try:
                    declared = int(value)
                except ValueError:
                    declared = -1
                if declared < 0 or declared > limit:
                    await _refuse(send, limit)
                    return
        received = 0
        refused = False

        async def counted_receive() -> Message:
            # Past the limit: answer 413 here and tell the app the client is gone (it
            # stops reading); whatever it answers then is dropped. Raising instead does
            # not work: FastAPI turns any error while reading a body into a 400.
            nonlocal received, refused
            if refused:
                return {"type": "http.disconnect"}
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > limit:
                    refused = True
                    await _refuse(send, limit)
                    return {"type": "http.disconnect"}
            return message

        async def guarded_send(message: Message) -> None:
            if not refused:
                await send(message)

        await self.app(scope, counted_receive, guarded_send)
