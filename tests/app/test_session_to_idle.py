"""Starting a session brings a finished engine back to idle first, and waits for the status
block to show it (issue 14, item 3: the first start after a finished session was always
refused, "the engine is finished, not idle", because the status read lagged the reset)."""

from __future__ import annotations

import asyncio
from typing import Any

from app.services.session_control import SessionController


class _LaggingEngine:
    """An engine whose published state follows a command only after a few reads, as the
    status block does (published every 10 ticks)."""

    def __init__(self, state: str, lag_reads: int) -> None:
        self._state = state
        self._pending: str | None = None
        self._lag = lag_reads
        self._reads = 0
        self.commands: list[str] = []

    def state(self) -> str:
        if self._pending is not None:
            self._reads += 1
            if self._reads > self._lag:
                self._state, self._pending = self._pending, None
        return self._state

    async def command(self, name: str, *args: Any, **kwargs: Any) -> Any:
        self.commands.append(name)
        self._pending, self._reads = "idle", 0
        return type("Reply", (), {"accepted": True})()

    async def wait_for_state(self, wanted: set[str], timeout_s: float) -> str:
        for _ in range(int(timeout_s / 0.001)):
            state = self.state()
            if state in wanted:
                return state
            await asyncio.sleep(0.001)
        return self.state()


def test_a_finished_engine_is_reset_and_seen_idle() -> None:
    engine = _LaggingEngine("finished", lag_reads=3)
    state = asyncio.run(SessionController._to_idle(object.__new__(SessionController), engine))
    assert state == "idle" and engine.commands == ["reset"]


def test_a_ready_engine_is_stopped_and_seen_idle() -> None:
    engine = _LaggingEngine("ready", lag_reads=5)
    state = asyncio.run(SessionController._to_idle(object.__new__(SessionController), engine))
    assert state == "idle" and engine.commands == ["stop"]


def test_an_idle_engine_gets_no_command() -> None:
    engine = _LaggingEngine("idle", lag_reads=0)
    state = asyncio.run(SessionController._to_idle(object.__new__(SessionController), engine))
    assert state == "idle" and engine.commands == []
