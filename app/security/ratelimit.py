"""Login rate limiting: failed logins per user name and per client address, in memory.

Each key (a user name, lower-cased, and a client address) keeps the times of its recent
attempts; one more is allowed while fewer than ``attempts_per_minute`` fall in the sliding
``window_s`` (60 s). An attempt is counted *before* the password is checked
(:meth:`LoginRateLimiter.reserve`) and un-counted when it succeeds
(:meth:`LoginRateLimiter.release`): concurrent guesses cannot all slip past the check, and
a success removes only its own attempt — other users' failures from the same address
still count. The state lives in this process (the app runs one worker) and is lost on
restart, which only gives a guesser one more window.

Behind a reverse proxy every client has the proxy's address unless uvicorn is told to trust
``X-Forwarded-For`` (``--proxy-headers``); the per-address limit then covers all clients.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable

_SWEEP_KEYS = 4096
"""Drop expired keys once this many are held (bounds memory under a spray of names)."""


class LoginRateLimiter:
    """Sliding-window counter of login attempts per user name and per client address.

    Thread-safe. ``clock`` returns seconds on a monotonic scale (injectable for tests).
    """

    def __init__(
        self,
        attempts_per_minute: int,
        *,
        window_s: float = 60.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if attempts_per_minute < 1:
            raise ValueError("attempts_per_minute must be at least 1")
        if not (math.isfinite(window_s) and window_s > 0.0):
            raise ValueError("window_s must be a positive number of seconds")
        self.limit = attempts_per_minute
        self.window_s = window_s
        self._clock = clock
        self._lock = threading.Lock()
        self._attempts: dict[str, deque[float]] = {}

    @staticmethod
    def _keys(username: str, address: str) -> tuple[str, str]:
        return f"user:{username.lower()}", f"addr:{address}"

    def _recent(self, key: str, now: float) -> deque[float]:
        stamps = self._attempts.get(key)
        if stamps is None:
            return deque()
        while stamps and stamps[0] <= now - self.window_s:
            stamps.popleft()
        if not stamps:
            del self._attempts[key]
        return stamps

    def _sweep(self, now: float) -> None:
        for key in list(self._attempts):
            self._recent(key, now)

    def reserve(self, username: str, address: str) -> float:
        """Count one login attempt now and return 0.0; or, when the name or the address has
        used up its window, count nothing and return the seconds until one is free."""
        with self._lock:
            now = self._clock()
            if len(self._attempts) >= _SWEEP_KEYS:
                self._sweep(now)
            wait_s = 0.0
            keys = self._keys(username, address)
            for key in keys:
                stamps = self._recent(key, now)
                if len(stamps) >= self.limit:
                    # Free once the attempt that filled the window leaves it.
                    wait_s = max(wait_s, stamps[-self.limit] + self.window_s - now)
            if wait_s > 0.0:
                return wait_s
            for key in keys:
                self._attempts.setdefault(key, deque()).append(now)
            return 0.0

    def release(self, username: str, address: str) -> None:
        """Un-count one reserved attempt: it succeeded (only that attempt is forgiven)."""
        with self._lock:
            for key in self._keys(username, address):
                stamps = self._attempts.get(key)
                if stamps:
                    stamps.pop()
                    if not stamps:
                        del self._attempts[key]

    def clear(self) -> None:
        """Forget every attempt."""
        with self._lock:
            self._attempts.clear()


def retry_after_header(wait_s: float) -> str:
    """The ``Retry-After`` value for ``wait_s``: whole seconds, rounded up, at least 1."""
    return str(max(1, math.ceil(wait_s)))
