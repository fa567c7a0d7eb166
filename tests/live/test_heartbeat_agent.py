"""The heartbeat agent tells a web side that is gone or hung from one that is busy.

End to end with a stand-in web process (:mod:`tests.live.web_side`) that runs a real engine
and session on the sim rig: a 2 s lock-holding task keeps the session running; a stopped
(SIGSTOP) or killed web side stops it with ``app_heartbeat_lost`` within the timeout plus
the agent's period, and the agent says which it saw.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import signal
import time
from multiprocessing import shared_memory

import pytest

from app.heartbeat_agent import PERIOD_S, AgentReason, describe, judge, process_state
from app.services.engine_service import fault_name, state_name
from engine.live.channel import Channel
from tests.live import web_side

APP_TIMEOUT_S = 0.5
"""The engine's app_heartbeat_timeout_s (engine.safety_limits)."""


def test_judge_tells_gone_stopped_hung_and_busy() -> None:
    # Busy (progress 2 s old, timeout 5 s): beat.
    assert judge(100, 100, "R", 2.0, 5.0) is AgentReason.BEATING
    assert judge(100, 100, "S", 0.0, 5.0) is AgentReason.BEATING
    assert judge(100, 1, "R", 0.0, 5.0) is AgentReason.WEB_GONE  # reparented to init
    assert judge(100, 100, "", 0.0, 5.0) is AgentReason.WEB_GONE  # no /proc entry
    assert judge(100, 100, "Z", 0.0, 5.0) is AgentReason.WEB_GONE
    assert judge(100, 100, "T", 0.0, 5.0) is AgentReason.WEB_STOPPED
    assert judge(100, 100, "t", 0.0, 5.0) is AgentReason.WEB_STOPPED
    assert judge(100, 100, "R", 5.01, 5.0) is AgentReason.WEB_HUNG
    assert describe(AgentReason.WEB_HUNG, 5.25) == "the web process made no progress for 5.2 s"
    assert describe(0, 0.0) == "" and describe(99, 0.0) == ""


def test_process_state_reads_proc() -> None:
    assert process_state(os.getpid()) == "R"  # we are running while we read it
    assert process_state(2**22 + 12345) == ""  # beyond pid_max: no such process


class _Web:
    """The stand-in web process and a read-only view of its engine's shared block."""

    def __init__(self, hung_timeout_s: float = 5.0) -> None:
        ctx = mp.get_context("spawn")
        self.conn, theirs = ctx.Pipe()
        self.proc = ctx.Process(target=web_side.main, args=(theirs, hung_timeout_s))
        self.proc.start()
        assert self.conn.poll(90.0), "the stand-in web process did not start its session"
        info = self.conn.recv()
        self.engine_pid: int = info["engine_pid"]
        self.shm: str = info["shm"]
        self.channel = Channel.attach(self.shm)

    def state(self) -> str:
        return state_name(self.channel.status().state)

    def wait_fault(self, timeout_s: float) -> float:
        """Seconds until the engine reports a latched fault (inf if none in time)."""
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout_s:
            if self.state() in ("fault", "estop"):
                return time.monotonic() - t0
            time.sleep(0.002)
        return float("inf")

    def close(self) -> None:
        if self.proc.is_alive():
            os.kill(self.proc.pid or 0, signal.SIGCONT)
            self.conn.send("stop")
            self.conn.poll(20.0)
            self.proc.join(10.0)
        if self.proc.is_alive():
            self.proc.kill()
        deadline = time.monotonic() + 15.0
        while process_state(self.engine_pid) not in ("", "Z") and time.monotonic() < deadline:
            time.sleep(0.1)
        if process_state(self.engine_pid) not in ("", "Z"):
            os.kill(self.engine_pid, signal.SIGKILL)
        self.channel.close()
        with contextlib.suppress(FileNotFoundError):  # left behind by a killed web side
            shared_memory.SharedMemory(self.shm).unlink()


@pytest.fixture
def web() -> object:
    w = _Web()
    yield w
    w.close()


def test_a_busy_web_side_keeps_its_session(web: _Web) -> None:
    states: set[str] = set()
    web.conn.send(2)  # hold the interpreter lock for 2 s: no thread of it can run
    t0 = time.monotonic()
    while time.monotonic() - t0 < 3.0:
        states.add(web.state())
        time.sleep(0.01)
    assert web.conn.poll(5.0)
    held_s = web.conn.recv()
    assert held_s >= 1.99  # the lock really was held that long
    assert states == {"running"}, f"the session left running: {states}"
    beat_n, _ = web.channel.app_heartbeat()
    assert beat_n > 0 and web.channel.agent_reason()[0] == AgentReason.BEATING


def test_a_stopped_web_side_stops_the_session(web: _Web) -> None:
    os.kill(web.proc.pid or 0, signal.SIGSTOP)
    try:
        took_s = web.wait_fault(5.0)
        assert fault_name(web.channel.status().fault) == "app_heartbeat_lost"
        assert web.channel.agent_reason()[0] == AgentReason.WEB_STOPPED
        # Bound: the agent notices within a period, the engine's timeout, its status every
        # 10 ticks, and this VM's stalls (generous: 0.5 s).
        assert took_s <= APP_TIMEOUT_S + PERIOD_S + 0.5, took_s
    finally:
        os.kill(web.proc.pid or 0, signal.SIGCONT)
    time.sleep(1.0)
    assert web.state() == "fault", "resumed by itself after the web side came back"


def test_a_killed_web_side_stops_the_session(web: _Web) -> None:
    web.proc.kill()  # SIGKILL: no clean-up in the web side runs
    took_s = web.wait_fault(5.0)
    assert fault_name(web.channel.status().fault) == "app_heartbeat_lost"
    assert web.channel.agent_reason()[0] == AgentReason.WEB_GONE
    assert took_s <= APP_TIMEOUT_S + PERIOD_S + 0.5, took_s


def test_a_hung_web_side_stops_the_session_after_the_hung_timeout() -> None:
    web = _Web(hung_timeout_s=1.0)
    try:
        web.conn.send(4)  # 4 s without progress: past the 1 s hung timeout
        took_s = web.wait_fault(6.0)
        assert fault_name(web.channel.status().fault) == "app_heartbeat_lost"
        code, stale_s = web.channel.agent_reason()
        assert code == AgentReason.WEB_HUNG and stale_s > 1.0
        assert 1.0 + APP_TIMEOUT_S - 0.1 <= took_s <= 1.0 + APP_TIMEOUT_S + PERIOD_S + 0.6
        assert web.conn.poll(6.0)
        web.conn.recv()
    finally:
        web.close()
