"""A stand-in app process for the orphan test: starts an engine, arms and runs a session,
reports the engine's pid, then waits to be killed (SIGKILL: no clean-up runs)."""

from __future__ import annotations

import time
from multiprocessing.connection import Connection

from app.engine_host import EngineConfig, EngineHandle, SessionSpec
from app.fault_bench import arm_until_ready, wait_state


def main(conn: Connection) -> None:
    handle = EngineHandle(EngineConfig(rig="sim", cpu=1, session=SessionSpec(rider="steady")))
    handle.start()
    arm_until_ready(handle)
    handle.command("start")
    wait_state(handle, "running", 5.0)
    conn.send({"engine_pid": handle.process.pid, "shm": handle.channel.name})
    while True:
        handle.beat()
        time.sleep(0.02)
