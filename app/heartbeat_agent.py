"""The app's heartbeat, beaten by a small process of its own: alive is told from busy.

The engine stops a session (a controlled braking ramp) when the app's heartbeat is older
than ``app_heartbeat_timeout_s`` (0.5 s): the clinic can no longer see or stop the patient.
That beat used to come from a thread of the web process. A thread needs the interpreter
lock, and on a loaded machine the web process held it, or its holder was not scheduled,
for longer than 0.5 s: a report build, a 256 MiB request body being parsed, a load of 10
from other programs. The engine then stopped sessions of patients who had done nothing.

So the beat the engine checks now comes from this agent, a child process of the web side
that does nothing else (no lock shared with the web, SCHED_FIFO priority 10 where
permitted, so a busy machine does not starve it either). Every :data:`PERIOD_S` it beats
unless

- its parent (the web process) is gone: killed, crashed (its pid is no longer our
  parent) — :attr:`AgentReason.WEB_GONE`;
- its parent is stopped (SIGSTOP, a debugger: state ``T``/``t`` in ``/proc``) —
  :attr:`AgentReason.WEB_STOPPED`;
- the web side's own *progress* beat (written by its event loop, or by the loop of a
  command-line tool) is older than ``hung_timeout_s`` — :attr:`AgentReason.WEB_HUNG`.

It writes the reason into the shared block before it stops beating, so the fault's detail
says which (docs/safety.md: what the heartbeat proves and what it does not). A web side
that is only busy keeps its session; one that is gone stops it within 0.5 s of the agent
noticing (≤ 20 ms), one that is hung within ``hung_timeout_s`` + 0.5 s.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import time
from enum import IntEnum
from multiprocessing.process import BaseProcess

PERIOD_S = 0.02
"""One beat every 20 ms: 25 chances within the engine's 0.5 s timeout."""
HUNG_TIMEOUT_S = 5.0
"""A web side whose progress beat is older than this is hung: the agent stops beating.
Longer than any legitimate busy spell measured (a 2 s lock-holding task, report builds of
~3 s, start-up of a load generator), short enough that a frozen clinic screen does not
leave a patient rendered unseen for long."""
AGENT_PRIORITY = 10
"""SCHED_FIFO priority: above every ordinary process, below the engine's loop (80)."""


class AgentReason(IntEnum):
    """Why the agent is not beating (0 while it is)."""

    BEATING = 0
    WEB_GONE = 1
    WEB_STOPPED = 2
    WEB_HUNG = 3
    ENGINE_GONE = 4


REASON_TEXT = {
    AgentReason.WEB_GONE: "the web process is gone",
    AgentReason.WEB_STOPPED: "the web process is stopped (SIGSTOP or a debugger)",
    AgentReason.WEB_HUNG: "the web process made no progress for {s:.1f} s",
    AgentReason.ENGINE_GONE: "the engine process is gone",
}


def describe(code: int, seconds: float) -> str:
    """The clinician's words for an agent reason ("" for none or an unknown code)."""
    try:
        reason = AgentReason(code)
    except ValueError:
        return ""
    return REASON_TEXT.get(reason, "").format(s=seconds)


def process_state(pid: int) -> str:
    """The one-letter state of ``pid`` from ``/proc`` ("" when it cannot be read)."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            raw = f.read(512)
    except OSError:
        return ""
    # The command name is in parentheses and may itself contain ") ": the state follows
    # the last one.
    end = raw.rfind(b")")
    return raw[end + 2 : end + 3].decode("ascii", "replace") if end >= 0 else ""


def judge(
    web_pid: int,
    parent_pid: int,
    web_state: str,
    progress_age_s: float,
    hung_timeout_s: float,
) -> AgentReason:
    """Whether to beat now (pure: the tests drive it with made-up states)."""
    if parent_pid != web_pid:
        return AgentReason.WEB_GONE
    if web_state in ("T", "t"):
        return AgentReason.WEB_STOPPED
    if web_state in ("Z", "X", ""):
        return AgentReason.WEB_GONE
    if progress_age_s > hung_timeout_s:
        return AgentReason.WEB_HUNG
    return AgentReason.BEATING


def agent_main(shm_name: str, web_pid: int, engine_pid: int, hung_timeout_s: float) -> None:
    """The agent process: beat until the web side or the engine is gone."""
    from engine.live.channel import Channel

    # Where real-time scheduling is refused it runs as an ordinary process: fine on an
    # idle machine.
    with contextlib.suppress(OSError, AttributeError):
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(AGENT_PRIORITY))
    try:
        channel = Channel.attach(shm_name)
    except (FileNotFoundError, ValueError):
        return
    last = AgentReason.BEATING
    try:
        while True:
            if process_state(engine_pid) in ("", "Z", "X"):
                channel.write_agent_reason(AgentReason.ENGINE_GONE, 0.0)
                return
            counter, ns = channel.progress()
            age = (time.monotonic_ns() - ns) * 1e-9 if counter > 0 else 0.0
            reason = judge(web_pid, os.getppid(), process_state(web_pid), age, hung_timeout_s)
            if reason is AgentReason.BEATING:
                if last is not AgentReason.BEATING:
                    channel.write_agent_reason(AgentReason.BEATING, 0.0)
                channel.beat()
            elif last is AgentReason.BEATING:
                channel.write_agent_reason(reason, age)
            last = reason
            if reason is AgentReason.WEB_GONE:
                return  # nobody to beat for, ever again: the engine brakes and leaves
            time.sleep(PERIOD_S)
    finally:
        channel.close()


def start_agent(shm_name: str, engine_pid: int, hung_timeout_s: float) -> BaseProcess:
    """Spawn the agent as a child of this (the web) process; it beats from its first loop."""
    ctx = mp.get_context("spawn")
    proc = ctx.Process(
        target=agent_main,
        args=(shm_name, os.getpid(), engine_pid, hung_timeout_s),
        name="wheelsim-heartbeat",
        daemon=True,
    )
    proc.start()
    return proc
