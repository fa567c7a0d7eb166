"""Login throttling that slows the guesser, not the account owner (OWASP ASVS V2.2).

Three counters of failed logins, each in a sliding ``window_s`` (60 s), all in memory:

* **per client and user name** (``attempts_per_minute``, 5): the fifth failure blocks that
  pair for one window, the next streak of five for two, then four … up to ``max_block_s``
  (15 min). A guesser at one address is stopped; the same name from anywhere else is not.
* **per client address** (``per_address``, 20), across names: a spray of names from one
  address is refused the same way (429 with ``Retry-After``).
* **per user name** across all clients (``name_ceiling``, 50): past it the name is under a
  distributed attack, and attempts for it from clients it does not trust are *slowed*
  (``slow_s`` before the password is checked), never refused.

A successful login trusts its browser for that name with a **device token** (OWASP's
"device cookie", kept only here, lost on restart). A client that presents a token trusted
for the name is counted on its own — the address's counter and the name's ceiling do not
apply — so the owner's usual browser signs in whatever others are trying.

An attempt is counted *before* the password is checked (:meth:`LoginRateLimiter.reserve`)
so concurrent guesses cannot all slip past, and :meth:`LoginRateLimiter.release` forgives
it when it succeeded. Each block and each start of a slow-down is reported in the
:class:`Admission` so the route can audit it for the admin. Behind a reverse proxy every
client has the proxy's address unless ``serve --forwarded-allow-ips`` names the proxy
(docs/clinic-api.md, "Behind a reverse proxy").
"""

from __future__ import annotations

import math
import secrets
import threading
import time
from collections import OrderedDict, deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

_SWEEP_KEYS = 4096
"""Drop expired state once this many keys are held (bounds memory under a spray of names)."""
_MAX_DEVICES = 4096
"""Trusted device tokens kept; the oldest is forgotten first (its browser is then untrusted)."""


@dataclass
class _Pair:
    stamps: deque[float] = field(default_factory=deque)
    strikes: int = 0
    blocked_until: float = 0.0
    last_s: float = 0.0


@dataclass(frozen=True)
class Admission:
    """What :meth:`LoginRateLimiter.reserve` decided for one attempt."""

    wait_s: float = 0.0
    """> 0: refused, answer 429 with this ``Retry-After``."""
    slow_s: float = 0.0
    """Let the attempt through only after this long (the name is under attack)."""
    events: tuple[tuple[str, dict[str, Any]], ...] = ()
    """Audit entries to write: ``("auth.login_throttled" | "auth.login_slowed", detail)``."""


class LoginRateLimiter:
    """The three counters and the trusted devices. Thread-safe; ``clock`` is monotonic
    seconds (injectable for tests)."""

    def __init__(
        self,
        attempts_per_minute: int,
        *,
        per_address: int | None = None,
        name_ceiling: int | None = None,
        window_s: float = 60.0,
        max_block_s: float = 900.0,
        slow_s: float = 2.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if attempts_per_minute < 1:
            raise ValueError("attempts_per_minute must be at least 1")
        if not (math.isfinite(window_s) and window_s > 0.0):
            raise ValueError("window_s must be a positive number of seconds")
        self.limit = attempts_per_minute
        self.per_address = per_address if per_address is not None else 4 * attempts_per_minute
        self.name_ceiling = name_ceiling if name_ceiling is not None else 10 * attempts_per_minute
        if self.per_address < 1 or self.name_ceiling < 1:
            raise ValueError("per_address and name_ceiling must be at least 1")
        self.window_s = window_s
        self.max_block_s = max(max_block_s, window_s)
        self.slow_s = slow_s
        self._clock = clock
        self._lock = threading.Lock()
        self._pairs: dict[tuple[str, str], _Pair] = {}
        self._windows: dict[str, deque[float]] = {}
        self._slowed_since: dict[str, float] = {}
        self._devices: OrderedDict[str, str] = OrderedDict()

    # -- helpers (called with the lock held) ---------------------------------------------

    def _recent(self, key: str, now: float) -> deque[float]:
        stamps = self._windows.get(key)
        if stamps is None:
            return deque()
        while stamps and stamps[0] <= now - self.window_s:
            stamps.popleft()
        if not stamps:
            del self._windows[key]
        return stamps

    def _count(self, key: str, now: float) -> int:
        stamps = self._recent(key, now)
        stamps.append(now)
        self._windows[key] = stamps
        return len(stamps)

    def _wait(self, key: str, limit: int, now: float) -> float:
        stamps = self._recent(key, now)
        if len(stamps) < limit:
            return 0.0
        return stamps[-limit] + self.window_s - now  # free once that attempt leaves

    def _sweep(self, now: float) -> None:
        for key in list(self._windows):
            self._recent(key, now)
        forget_s = self.max_block_s + self.window_s
        for pair_key, pair in list(self._pairs.items()):
            if pair.blocked_until <= now and now - pair.last_s > forget_s:
                del self._pairs[pair_key]
        for name, since in list(self._slowed_since.items()):
            if now - since > self.window_s:
                del self._slowed_since[name]

    def _who(self, name: str, address: str, device: str | None) -> tuple[str, bool]:
        trusted = device is not None and self._devices.get(device) == name
        return (f"dev:{device}" if trusted else f"addr:{address}"), trusted

    # -- the API -------------------------------------------------------------------------

    def trusts(self, device: str | None, username: str) -> bool:
        """Whether ``device`` signed in as ``username`` here before."""
        with self._lock:
            return device is not None and self._devices.get(device) == username.lower()

    def reserve(self, username: str, address: str, device: str | None = None) -> Admission:
        """Decide one attempt; count it unless refused."""
        name = username.lower()
        with self._lock:
            now = self._clock()
            if len(self._windows) + len(self._pairs) >= _SWEEP_KEYS:
                self._sweep(now)
            who, trusted = self._who(name, address, device)
            pair = self._pairs.get((who, name))
            if pair is not None and pair.blocked_until > now:
                return Admission(wait_s=pair.blocked_until - now)
            if not trusted:
                wait_s = self._wait(f"addr:{address}", self.per_address, now)
                if wait_s > 0.0:
                    return Admission(wait_s=wait_s)
                self._count(f"addr:{address}", now)
            if pair is None:
                pair = self._pairs[(who, name)] = _Pair()
            while pair.stamps and pair.stamps[0] <= now - self.window_s:
                pair.stamps.popleft()
            pair.stamps.append(now)
            pair.last_s = now
            events: list[tuple[str, dict[str, Any]]] = []
            if len(pair.stamps) >= self.limit:
                pair.strikes += 1
                block_s = min(self.window_s * 2.0 ** (pair.strikes - 1), self.max_block_s)
                pair.blocked_until = now + block_s
                pair.stamps.clear()
                detail = {"address": address, "trusted_device": trusted}
                detail |= {"blocked_s": block_s, "strike": pair.strikes}
                events.append(("auth.login_throttled", detail))
            failures = self._count(f"name:{name}", now)
            slow_s = 0.0
            if failures > self.name_ceiling and not trusted:
                slow_s = self.slow_s
                since = self._slowed_since.get(name)
                if since is None or now - since > self.window_s:
                    self._slowed_since[name] = now
                    detail = {"failures_in_window": failures, "slow_s": slow_s}
                    events.append(("auth.login_slowed", detail))
            return Admission(slow_s=slow_s, events=tuple(events))

    def release(self, username: str, address: str, device: str | None = None) -> str:
        """The reserved attempt succeeded: forgive it, clear the pair's blocks, and return
        the device token that trusts this client for ``username`` from now on."""
        name = username.lower()
        with self._lock:
            who, trusted = self._who(name, address, device)
            self._pairs.pop((who, name), None)
            self._pairs.pop((f"addr:{address}", name), None)
            keys = [f"name:{name}"] + ([] if trusted else [f"addr:{address}"])
            for key in keys:
                stamps = self._windows.get(key)
                if stamps:
                    stamps.pop()
                    if not stamps:
                        del self._windows[key]
            if trusted and device is not None:
                self._devices.move_to_end(device)
                return device
            token = secrets.token_urlsafe(32)
            self._devices[token] = name
            while len(self._devices) > _MAX_DEVICES:
                self._devices.popitem(last=False)
            return token

    def clear(self) -> None:
        """Forget every attempt, block and trusted device."""
        with self._lock:
            self._pairs.clear()
            self._windows.clear()
            self._slowed_since.clear()
            self._devices.clear()


def retry_after_header(wait_s: float) -> str:
    """The ``Retry-After`` value for ``wait_s``: whole seconds, rounded up, at least 1."""
    return str(max(1, math.ceil(wait_s)))
