"""tests/live: every test must leave no process, thread or shared-memory block behind."""

from __future__ import annotations

import multiprocessing
import os
import threading
import time
from collections.abc import Iterator

import pytest

from engine.live.channel import BLOCK_PREFIX


def _shm() -> set[str]:
    """This test process's shared blocks (named after its pid by Channel.create): other
    programs on a shared machine create and drop blocks of their own meanwhile."""
    mine = f"{BLOCK_PREFIX}{os.getpid()}_"
    try:
        return {n for n in os.listdir("/dev/shm") if n.startswith(mine)}
    except OSError:
        return set()


@pytest.fixture(autouse=True)
def no_leaks() -> Iterator[None]:
    procs = {p.pid for p in multiprocessing.active_children()}
    threads = {t.ident for t in threading.enumerate()}
    shm = _shm()
    yield
    deadline = time.monotonic() + 3.0  # joins and unlinks may take a moment
    while True:
        left_procs = [p for p in multiprocessing.active_children() if p.pid not in procs]
        left_threads = [t for t in threading.enumerate() if t.ident not in threads and t.is_alive()]
        left_shm = sorted(_shm() - shm)
        if not (left_procs or left_threads or left_shm) or time.monotonic() > deadline:
            break
        time.sleep(0.05)
    for p in left_procs:
        p.kill()
        p.join(2.0)
    assert not left_procs, f"processes left behind: {left_procs}"
    assert not left_threads, f"threads left behind: {left_threads}"
    assert not left_shm, f"shared-memory blocks left behind: {left_shm}"
