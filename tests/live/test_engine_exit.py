"""The engine ends through its safe path when told to by a signal or when its app dies."""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import signal
import time
from multiprocessing import shared_memory

from app.engine_host import EngineConfig, EngineHandle, SessionSpec
from app.fault_bench import arm_until_ready, wait_state
from engine.live.loop import ORPHAN_EXIT_S
from tests.live import orphan_parent


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # A zombie (exited, not yet reaped by init) counts as gone.
    with open(f"/proc/{pid}/stat") as f:
        return f.read().split(")")[-1].split()[0] != "Z"


def test_sigterm_runs_the_safe_shutdown_path() -> None:
    handle = EngineHandle(
        EngineConfig(rig="sim", cpu=1, session=SessionSpec(rider="steady"))
    ).start()
    try:
        arm_until_ready(handle)
        assert handle.command("start").accepted
        wait_state(handle, "running", 5.0)
        os.kill(handle.process.pid, signal.SIGTERM)
        final = handle.wait_done(10.0)
        # The normal end of engine_main: the final report (sent after the loop's
        # driver.safe_stop()), naming why it ended, and a clean exit code.
        assert final.get("done") is True, final
        assert final["exit_reason"] == "SIGTERM"
        assert handle.process.exitcode == 0
    finally:
        handle.kill()


def test_engine_leaves_when_its_app_is_killed() -> None:
    ctx = mp.get_context("spawn")
    ours, theirs = ctx.Pipe()
    parent = ctx.Process(target=orphan_parent.main, args=(theirs,))
    parent.start()
    engine_pid = 0
    shm = ""
    try:
        assert ours.poll(60.0), "the stand-in app did not start its engine"
        info = ours.recv()
        engine_pid, shm = info["engine_pid"], info["shm"]
        assert _alive(engine_pid)
        parent.kill()  # SIGKILL: the app's own clean-up never runs
        parent.join(5.0)
        deadline = time.monotonic() + ORPHAN_EXIT_S[1] + 5.0
        while _alive(engine_pid) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not _alive(engine_pid), "the orphaned engine kept running"
    finally:
        if engine_pid and _alive(engine_pid):
            os.kill(engine_pid, signal.SIGKILL)
        if parent.is_alive():
            parent.kill()
            parent.join(5.0)
        if shm:  # the dead app could not unlink its block
            with contextlib.suppress(FileNotFoundError):
                block = shared_memory.SharedMemory(shm)
                block.close()
                block.unlink()
