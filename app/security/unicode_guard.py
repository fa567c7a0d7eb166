"""Lone surrogates in a JSON body are refused with 422 before any route sees them.

JSON may spell a UTF-16 surrogate half on its own (``"\\ud800"``); Python decodes it into a
``str`` that no UTF-8 encoder accepts. Such a name reached FastAPI's 422 handler, which
echoes the input, and the reply itself raised ``UnicodeEncodeError`` (a 500, and the next
request on the keep-alive connection was reset); past validation it would have failed in
the database driver. Valid UTF-8 on the wire cannot carry a surrogate (it is a 400: not
readable JSON), so only the ``\\uD8xx``–``\\uDFxx`` escapes need a look: the body is parsed
here only when its bytes hold one, which a normal request never does.
"""

from __future__ import annotations

import json
import re
from typing import Any

from starlette.types import ASGIApp, Message, Receive, Scope, Send

_SURROGATE_ESCAPE = re.compile(rb"\\u[dD][89a-fA-F]")
_SURROGATE = re.compile("[\ud800-\udfff]")


def lone_surrogate(value: Any) -> str | None:
    """The first lone surrogate in a decoded JSON value (keys included) as ``U+XXXX``."""
    stack = [value]
    while stack:
        item = stack.pop()
        if isinstance(item, str):
            found = _SURROGATE.search(item)
            if found:
                return f"U+{ord(found.group()):04X}"
        elif isinstance(item, dict):
            stack.extend(item.keys())
            stack.extend(item.values())
        elif isinstance(item, list):
            stack.extend(item)
    return None


async def _refuse(send: Send, where: str) -> None:
    body = json.dumps(
        {
            "detail": [
                {
                    "type": "unicode",
                    "loc": ["body"],
                    "msg": f"text holds a lone surrogate ({where}): send valid Unicode",
                }
            ]
        }
    ).encode()
    headers = [(b"content-type", b"application/json"), (b"content-length", b"%d" % len(body))]
    await send({"type": "http.response.start", "status": 422, "headers": headers})
    await send({"type": "http.response.body", "body": body})


class UnicodeGuardMiddleware:
    """Refuses a JSON body that decodes to a lone surrogate (see the module). Runs after
    the body limit, so what it buffers is bounded."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope.get("method") in ("GET", "HEAD", "OPTIONS"):
            await self.app(scope, receive, send)
            return
        messages: list[Message] = []
        chunks: list[bytes] = []
        while True:
            message = await receive()
            messages.append(message)
            if message["type"] != "http.request":
                break
            chunks.append(message.get("body", b""))
            if not message.get("more_body", False):
                break
        body = b"".join(chunks)
        if _SURROGATE_ESCAPE.search(body):
            try:
                where = lone_surrogate(json.loads(body))
            except (ValueError, RecursionError):
                where = None  # not JSON (or too deep): the route's own parsing refuses it
            if where is not None:
                await _refuse(send, where)
                return
        replay = iter(messages)

        async def replayed() -> Message:
            return next(replay, None) or await receive()

        await self.app(scope, replayed, send)
