"""Real-time set-up of the loop process and its clock: priority, memory, GC, deadlines.

Measured on this machine (live-engine issue): asyncio timers miss 1–5 % of 1 kHz deadlines
and a thread in a busy web process stalls for milliseconds under the GIL or the garbage
collector. So the loop runs in its own process that asks for SCHED_FIFO, locks its memory,
freezes the garbage collector after start-up, sleeps to absolute deadlines and spins the
last stretch. Each step falls back cleanly where it is not permitted and says so in
:class:`RtStatus`.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import gc
import os
import time
from dataclasses import dataclass

MCL_CURRENT = 1
MCL_FUTURE = 2


@dataclass(frozen=True)
class RtStatus:
    """What the real-time set-up achieved; every field says why when it could not."""

    sched_fifo: bool
    priority: int
    memory_locked: bool
    cpu: int | None
    gc_frozen: bool
    notes: tuple[str, ...]

    def to_dict(self) -> dict[str, object]:
        return {
            "sched_fifo": self.sched_fifo,
            "priority": self.priority,
            "memory_locked": self.memory_locked,
            "cpu": self.cpu,
            "gc_frozen": self.gc_frozen,
            "notes": list(self.notes),
        }


def _set_fifo(priority: int, notes: list[str]) -> bool:
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        return True
    except (PermissionError, OSError, AttributeError) as exc:
        notes.append(f"SCHED_FIFO not permitted ({exc.__class__.__name__}): normal priority")
        return False


def _lock_memory(notes: list[str]) -> bool:
    name = ctypes.util.find_library("c")
    if name is None:
        notes.append("libc not found: memory not locked")
        return False
    try:
        libc = ctypes.CDLL(name, use_errno=True)
        if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
            notes.append(f"mlockall failed (errno {ctypes.get_errno()}): memory not locked")
            return False
        return True
    except (OSError, AttributeError) as exc:
        notes.append(f"mlockall unavailable ({exc}): memory not locked")
        return False


def _pin_cpu(cpu: int | None, notes: list[str]) -> int | None:
    if cpu is None:
        return None
    try:
        available = os.sched_getaffinity(0)
        if cpu not in available:
            notes.append(f"CPU {cpu} not available: not pinned")
            return None
        os.sched_setaffinity(0, {cpu})
        return cpu
    except (OSError, AttributeError) as exc:
        notes.append(f"CPU pinning unavailable ({exc}): not pinned")
        return None


def enter_realtime(
    priority: int = 80, cpu: int | None = None, lock_memory: bool = True
) -> RtStatus:
    """Ask for real-time scheduling; call after all start-up allocation is done."""
    notes: list[str] = []
    pinned = _pin_cpu(cpu, notes)
    fifo = _set_fifo(priority, notes) if priority > 0 else False
    locked = _lock_memory(notes) if lock_memory else False
    # Everything allocated so far is moved out of the collector's view; the loop itself
    # allocates little, and the collector is off so it never pauses a tick.
    gc.collect()
    gc.freeze()
    gc.disable()
    return RtStatus(fifo, priority if fifo else 0, locked, pinned, True, tuple(notes))


def leave_realtime() -> None:
    """Back to normal scheduling and a working garbage collector (for clean shutdown)."""
    with contextlib.suppress(PermissionError, OSError, AttributeError):
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    gc.enable()
    gc.unfreeze()


def sleep_until_ns(deadline_ns: int, spin_ns: int = 150_000) -> int:
    """Sleep to ``deadline_ns`` on the monotonic clock: a coarse sleep, then a spin for
    the last ``spin_ns`` (the kernel's wake-up latency is tens of µs). Returns now [ns]."""
    now = time.monotonic_ns()
    remaining = deadline_ns - now - spin_ns
    if remaining > 0:
        time.sleep(remaining * 1e-9)
    now = time.monotonic_ns()
    while now < deadline_ns:
        now = time.monotonic_ns()
    return now


class JitterStats:
    """Period jitter |period − nominal| in a preallocated 1 µs histogram (no allocation per
    tick), and deadline misses (a tick that ends after the next tick's deadline)."""

    def __init__(self, period_ns: int, max_us: int = 20_000) -> None:
        self.period_ns = period_ns
        self._bins = [0] * (max_us + 1)
        self._max_bin = max_us
        self.ticks = 0
        self.missed = 0
        self.max_us = 0.0
        self._last_ns = 0

    def record(self, start_ns: int) -> None:
        last = self._last_ns
        self._last_ns = start_ns
        if last == 0:
            return
        jitter_us = abs(start_ns - last - self.period_ns) / 1000.0
        b = int(jitter_us)
        self._bins[b if b < self._max_bin else self._max_bin] += 1
        self.ticks += 1
        if jitter_us > self.max_us:
            self.max_us = jitter_us

    def percentile_us(self, q: float) -> float:
        """Upper edge of the bin holding the q-quantile [µs] (resolution 1 µs)."""
        if self.ticks == 0:
            return 0.0
        target = q * self.ticks
        acc = 0
        for i, count in enumerate(self._bins):
            acc += count
            if acc >= target:
                return float(i + 1) if i < self._max_bin else self.max_us
        return self.max_us

    def summary(self) -> dict[str, float | int]:
        return {
            "ticks": self.ticks,
            "missed": self.missed,
            "p50": self.percentile_us(0.50),
            "p99": self.percentile_us(0.99),
            "p999": self.percentile_us(0.999),
            "max": self.max_us,
        }


def bare_loop_jitter(
    seconds: float, period_ns: int, priority: int, cpu: int | None
) -> dict[str, object]:
    """The same real-time set-up and sleep-to-deadline loop with an empty tick: the
    baseline the machine itself allows (run in its own process, beside nothing else)."""
    rt = enter_realtime(priority, cpu)
    stats = JitterStats(period_ns)
    deadline = time.monotonic_ns() + period_ns
    for _ in range(max(1, int(seconds * 1e9 / period_ns))):
        now = sleep_until_ns(deadline)
        stats.record(now)
        deadline += period_ns
        after = time.monotonic_ns()
        if after > deadline:
            stats.missed += 1
            if after > deadline + period_ns:
                deadline += (after - deadline) // period_ns * period_ns
    leave_realtime()
    return {"rt": rt.to_dict(), **stats.summary()}
