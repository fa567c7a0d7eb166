"""A stand-in web process for the heartbeat tests: starts an engine, runs a session with
the virtual rider, beats its progress like the app's event loop, and on request holds the
interpreter lock for a while (a C call through ``ctypes.PyDLL`` keeps it), as a report
build or a huge request body would."""

from __future__ import annotations

import ctypes
import time
from multiprocessing.connection import Connection

from app.engine_host import EngineConfig, EngineHandle, SessionSpec
from app.fault_bench import arm_until_ready, wait_state


def main(conn: Connection, hung_timeout_s: float) -> None:
    handle = EngineHandle(
        EngineConfig(
            rig="sim", cpu=1, session=SessionSpec(rider="steady"), hung_timeout_s=hung_timeout_s
        )
    )
    handle.start()
    arm_until_ready(handle)
    handle.command("start")
    wait_state(handle, "running", 5.0)
    agent = handle.agent
    assert agent is not None
    conn.send({"engine_pid": handle.process.pid, "shm": handle.channel.name})
    libc = ctypes.PyDLL(None)  # PyDLL: the call keeps the interpreter lock
    while True:
        handle.beat()
        if conn.poll(0.02):
            msg = conn.recv()
            if msg == "stop":
                handle.stop()
                conn.send("stopped")
                return
            t0 = time.monotonic()
            libc.sleep(int(msg))  # the lock held for that many seconds
            conn.send(time.monotonic() - t0)
