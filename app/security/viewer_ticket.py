"""Tickets for the embedded 3-D view on another site: a login without cookies.

Without a GPU, a same-origin frame's WebGL is composited on the page's own main thread,
so the embedded view starves the live plots. A frame from another *site* runs in its own
renderer process (Chromium's site isolation). Such a frame gets none of the page's
cookies (they are SameSite=Strict, and third-party besides), so the page asks
``GET /api/viewer/embed`` for a URL carrying a ticket in its path,
``/viewer/t/<ticket>/`` — in the path, because viser's client opens its WebSocket at its
page's URL minus the query.

A ticket is ``s<login session id>.<HMAC-SHA256>`` (or ``t<API token id>.<mac>``) under a
key drawn at start-up: it is worth exactly the credential it was minted from, dies with it
(sign-out, idle logoff, deactivated user, revoked token) and with a restart of the app, and
cannot be forged for another login. Using it does not count as activity (watching does not
keep a login alive, as ``/api/live``).
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import re
import secrets

from sqlalchemy.orm import Session

from app.db.models import ApiToken, LoginSession, utcnow
from app.security.auth import Principal, is_idle

_TICKET = re.compile(r"^([st])([1-9][0-9]{0,17})\.([A-Za-z0-9_-]{43})$")


class ViewerTickets:
    """Mints and checks tickets with one random key per app process."""

    def __init__(self, key: bytes | None = None) -> None:
        self._key = key if key is not None else secrets.token_bytes(32)

    def _mac(self, kind: str, ident: int) -> str:
        digest = hmac.new(self._key, f"viewer:{kind}{ident}".encode(), hashlib.sha256).digest()
        return base64.urlsafe_b64encode(digest).rstrip(b"=").decode("ascii")

    def mint(self, principal: Principal) -> str:
        if principal.login_session_id is not None:
            return f"s{principal.login_session_id}.{self._mac('s', principal.login_session_id)}"
        if principal.token_id is not None:
            return f"t{principal.token_id}.{self._mac('t', principal.token_id)}"
        raise ValueError("a principal without a login session or token")

    def resolve(self, db: Session, ticket: str, idle_logoff_s: float) -> Principal | None:
        """The principal a ticket stands for, or None (malformed, forged, or its credential
        no longer signs anyone in)."""
        match = _TICKET.match(ticket)
        if match is None:
            return None
        kind, ident_text, mac = match.groups()
        ident = int(ident_text)
        if not hmac.compare_digest(mac, self._mac(kind, ident)):
            return None
        if kind == "s":
            login = db.get(LoginSession, ident)
            if login is None or login.ended_at is not None or not login.user.active:
                return None
            if is_idle(login, idle_logoff_s, utcnow()):
                return None
            return Principal(user=login.user, via="cookie", login_session_id=login.id)
        token = db.get(ApiToken, ident)
        if token is None or token.revoked or not token.user.active:
            return None
        return Principal(user=token.user, via="token", token_id=token.id)
