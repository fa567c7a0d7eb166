"""The engine ⇄ app boundary in shared memory: telemetry ring, status, commands, heartbeats.

One ``multiprocessing.shared_memory`` block holds, at fixed offsets:

- a header (magic, layout version, sizes), so a reader refuses a mismatched layout;
- the engine's status (tick, state, fault, real-time flags, loop figures, heartbeat);
- the app's heartbeat (a counter and its monotonic time, written by the app's heartbeat
  agent, :mod:`app.heartbeat_agent`), the web side's progress beat the agent watches, and
  the agent's reason when it stops beating;
- the latched fault's detail in words (written by the engine when a fault latches);
- a command ring (app → engine) and a reply ring (engine → app);
- a telemetry ring holding every tick with its sequence number.

Every ring has one writer. A slot is written as: its sequence number set to −1, the data,
then the sequence number; the head counter is bumped last. A reader that finds a slot's
sequence different from the one it expects (before or after copying) knows it was
overwritten and counts the samples as lost — never silently mixed. Stores are ordered on
x86-64 (TSO), which this relies on. The engine never blocks on the app: a slow reader
loses old telemetry, it cannot stall the loop.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import struct
import time
from dataclasses import dataclass
from multiprocessing import shared_memory

import numpy as np
import numpy.typing as npt

from engine.codes import COMMAND_CODES, COMMANDS, N_FIELDS

BLOCK_PREFIX = "wheelsim_"
MAGIC = 0x57534D31  # "WSM1"
LAYOUT_VERSION = 4


_HEADER = struct.Struct("<IIIIII")  # magic, version, telemetry slots, fields, cmd slots, reply
_STATUS = struct.Struct("<qqdiiiiqdddq")
# seq, tick, t_s, state, fault, sched_fifo, mem_locked, missed, p99_us, p999_us, max_us, hb_ns
_APP_HB = struct.Struct("<qq")  # counter, monotonic ns
_AGENT_WHY = struct.Struct("<qd")  # AgentReason code, seconds (how stale the progress was)
_CMD = struct.Struct("<qiiffff96s")  # seq, code, authorised, 4 args, text
_REPLY = struct.Struct("<qiiq96s")  # seq answered, accepted, state, telemetry seq, reason
_HEAD = struct.Struct("<q")
FAULT_TEXT_BYTES = 240
_FAULT_TEXT = struct.Struct(f"<q{FAULT_TEXT_BYTES}s")  # fault number (−1 while written), UTF-8

OFF_HEADER = 0
OFF_STATUS = 64
OFF_APP_HB = 192
OFF_PROGRESS = OFF_APP_HB + 16  # same layout as the heartbeat, written by the web side
OFF_AGENT_WHY = OFF_APP_HB + 32
OFF_FAULT_TEXT = 256
OFF_CMD_HEAD = 512
OFF_CMD = 576
CMD_SLOTS = 64
OFF_REPLY_HEAD = OFF_CMD + CMD_SLOTS * _CMD.size
OFF_REPLY = OFF_REPLY_HEAD + 64
REPLY_SLOTS = 64
OFF_TELEM_HEAD = OFF_REPLY + REPLY_SLOTS * _REPLY.size
OFF_TELEM = OFF_TELEM_HEAD + 64


def telemetry_struct() -> struct.Struct:
    return struct.Struct("<q" + "d" * N_FIELDS)


_TELEM = telemetry_struct()
_RING_DTYPE = np.dtype([("seq", "<i8"), ("v", "<f8", (N_FIELDS,))])
assert _RING_DTYPE.itemsize == _TELEM.size


@dataclass(frozen=True)
class EngineStatus:
    tick: int
    t_s: float
    state: int
    fault: int
    sched_fifo: bool
    memory_locked: bool
    missed: int
    jitter_p99_us: float
    jitter_p999_us: float
    jitter_max_us: float
    heartbeat_ns: int


@dataclass(frozen=True)
class Reply:
    seq: int
    accepted: bool
    state: int
    reason: str
    tick: int = -1
    """Telemetry seq of the tick that handled the command (its sample comes after it)."""


def _view(shm: shared_memory.SharedMemory) -> memoryview:
    buf = shm.buf
    if buf is None:
        raise ValueError(f"shared block {shm.name!r} is closed")
    return buf


class Channel:
    """A view of the shared block; ``create`` in the app, ``attach`` in the engine."""

    def __init__(self, shm: shared_memory.SharedMemory, owner: bool, slots: int) -> None:
        self.shm = shm
        self.buf: memoryview = _view(shm)
        self.owner = owner
        self.slots = slots
        self._cmd_tail = 0  # engine's read position in the command ring
        self._reply_tail = 0  # app's read position in the reply ring
        self._telem_tail = 0  # app's read position in the telemetry ring
        self.lost_samples = 0

    @staticmethod
    def size_for(slots: int) -> int:
        return OFF_TELEM + slots * _TELEM.size

    @classmethod
    def create(cls, slots: int = 65536, name: str | None = None) -> Channel:
        if slots < 16:
            raise ValueError(f"telemetry slots must be ≥ 16, got {slots}")
        if name is None:
            # Named after the creating process: a leak check (tests/live) can tell our
            # blocks from other programs' on a shared machine.
            name = f"{BLOCK_PREFIX}{os.getpid()}_{secrets.token_hex(4)}"
        shm = shared_memory.SharedMemory(name=name, create=True, size=cls.size_for(slots))
        buf = _view(shm)
        buf[: cls.size_for(slots)] = bytes(cls.size_for(slots))
        _HEADER.pack_into(
            buf, OFF_HEADER, MAGIC, LAYOUT_VERSION, slots, N_FIELDS, CMD_SLOTS, REPLY_SLOTS
        )
        return cls(shm, True, slots)

    @classmethod
    def attach(cls, name: str) -> Channel:
        shm = shared_memory.SharedMemory(name=name, create=False)
        magic, version, slots, fields, cmd_slots, reply_slots = _HEADER.unpack_from(_view(shm), 0)
        if (magic, version, fields, cmd_slots, reply_slots) != (
            MAGIC,
            LAYOUT_VERSION,
            N_FIELDS,
            CMD_SLOTS,
            REPLY_SLOTS,
        ):
            shm.close()
            raise ValueError(f"shared block {name!r} has an incompatible layout")
        return cls(shm, False, slots)

    @property
    def name(self) -> str:
        return self.shm.name

    def close(self) -> None:
        self.buf = memoryview(b"")  # release our view so the block can close
        self.shm.close()
        if self.owner:
            with contextlib.suppress(FileNotFoundError):
                self.shm.unlink()

    # -- engine side ------------------------------------------------------------------
    def write_telemetry(self, values: tuple[float, ...]) -> None:
        """Append one tick (real-time safe: two pack_into calls)."""
        buf = self.buf
        (head,) = _HEAD.unpack_from(buf, OFF_TELEM_HEAD)
        off = OFF_TELEM + (head % self.slots) * _TELEM.size
        _HEAD.pack_into(buf, off, -1)
        _TELEM.pack_into(buf, off, head, *values)
        _HEAD.pack_into(buf, OFF_TELEM_HEAD, head + 1)

    def write_status(self, status: EngineStatus) -> None:
        # Packed aside, then copied in one memcpy: struct's pack_into zero-fills its target
        # first and writes integers byte by byte, so a reader in the other process could
        # see zeros or half-written fields (state "idle", a heartbeat at time 0).
        self.buf[OFF_STATUS : OFF_STATUS + _STATUS.size] = _STATUS.pack(
            0,
            status.tick,
            status.t_s,
            status.state,
            status.fault,
            int(status.sched_fifo),
            int(status.memory_locked),
            status.missed,
            status.jitter_p99_us,
            status.jitter_p999_us,
            status.jitter_max_us,
            status.heartbeat_ns,
        )

    def write_fault_text(self, number: int, text: str) -> None:
        """The latched fault's detail (``code: what was seen``), for the app to show.

        Written only when a fault latches (not per tick): the number goes to −1, then the
        text, then the number (``number`` counts the session's faults), so a reader never
        takes a half-written text for a whole one. Cut to :data:`FAULT_TEXT_BYTES` of UTF-8
        at a character boundary."""
        raw = text.encode("utf-8")[:FAULT_TEXT_BYTES].decode("utf-8", "ignore").encode()
        buf = self.buf
        _HEAD.pack_into(buf, OFF_FAULT_TEXT, -1)
        buf[OFF_FAULT_TEXT + 8 : OFF_FAULT_TEXT + 8 + FAULT_TEXT_BYTES] = raw.ljust(
            FAULT_TEXT_BYTES, b"\0"
        )
        _HEAD.pack_into(buf, OFF_FAULT_TEXT, number)

    def fault_text(self) -> tuple[int, str]:
        """(number, text) of the latest latched fault; (0, "") before any. Retries while
        the engine is writing it."""
        for _ in range(100):
            before, raw = _FAULT_TEXT.unpack_from(self.buf, OFF_FAULT_TEXT)
            (after,) = _HEAD.unpack_from(self.buf, OFF_FAULT_TEXT)
            if before >= 0 and before == after:
                return int(before), raw.rstrip(b"\0").decode("utf-8", "replace")
            time.sleep(0.0001)
        return -1, ""

    def poll_command(self) -> tuple[int, str, bool, tuple[float, ...], str] | None:
        """The next command from the app, or None (one 8-byte read when there is none)."""
        buf = self.buf
        (head,) = _HEAD.unpack_from(buf, OFF_CMD_HEAD)
        tail = self._cmd_tail
        if tail >= head:
            return None
        if head - tail > CMD_SLOTS:
            tail = head - CMD_SLOTS  # the app outran us: the oldest are gone
        seq, code, auth, a0, a1, a2, a3, text = _CMD.unpack_from(
            buf, OFF_CMD + (tail % CMD_SLOTS) * _CMD.size
        )
        self._cmd_tail = tail + 1
        if seq != tail or not 1 <= code <= len(COMMANDS):
            return (tail, "invalid", False, (), "")
        return (
            seq,
            COMMANDS[code - 1],
            bool(auth),
            (a0, a1, a2, a3),
            text.rstrip(b"\0").decode("utf-8", "replace"),
        )

    def reply(self, seq: int, accepted: bool, state: int, reason: str) -> None:
        buf = self.buf
        (head,) = _HEAD.unpack_from(buf, OFF_REPLY_HEAD)
        (tick,) = _HEAD.unpack_from(buf, OFF_TELEM_HEAD)  # this tick's sample comes next
        off = OFF_REPLY + (head % REPLY_SLOTS) * _REPLY.size
        _REPLY.pack_into(buf, off, seq, int(accepted), state, tick, reason.encode()[:96])
        _HEAD.pack_into(buf, OFF_REPLY_HEAD, head + 1)

    def app_heartbeat(self) -> tuple[int, int]:
        # One copy out, then unpack (see write_status): never a half-written beat.
        counter, ns = _APP_HB.unpack(self.buf[OFF_APP_HB : OFF_APP_HB + _APP_HB.size])
        return int(counter), int(ns)

    # -- app side ---------------------------------------------------------------------
    def send_command(
        self,
        name: str,
        args: tuple[float, ...] = (),
        text: str = "",
        authorised: bool = False,
    ) -> int:
        """Queue a command; returns its sequence number (to match the reply)."""
        code = COMMAND_CODES.get(name)
        if code is None:
            raise ValueError(f"unknown engine command {name!r}; known: {', '.join(COMMANDS)}")
        raw = text.encode()
        if len(raw) > 96:
            raise ValueError("command text is limited to 96 bytes")
        padded = ((*tuple(float(a) for a in args), 0.0, 0.0, 0.0, 0.0))[:4]
        buf = self.buf
        (head,) = _HEAD.unpack_from(buf, OFF_CMD_HEAD)
        _CMD.pack_into(
            buf, OFF_CMD + (head % CMD_SLOTS) * _CMD.size, head, code, int(authorised), *padded, raw
        )
        _HEAD.pack_into(buf, OFF_CMD_HEAD, head + 1)
        return int(head)

    def replies(self) -> list[Reply]:
        buf = self.buf
        (head,) = _HEAD.unpack_from(buf, OFF_REPLY_HEAD)
        out: list[Reply] = []
        tail = max(self._reply_tail, head - REPLY_SLOTS)
        while tail < head:
            seq, acc, state, tick, reason = _REPLY.unpack_from(
                buf, OFF_REPLY + (tail % REPLY_SLOTS) * _REPLY.size
            )
            text = reason.rstrip(b"\0").decode("utf-8", "replace")
            out.append(Reply(seq, bool(acc), state, text, tick))
            tail += 1
        self._reply_tail = tail
        return out

    def beat(self) -> None:
        """The app's heartbeat, the one the engine checks: call at least every 100 ms while
        the app is alive (in the app, the heartbeat agent process does)."""
        self._beat_at(OFF_APP_HB)

    def beat_progress(self) -> None:
        """The web side's progress beat (its event loop turned): the heartbeat agent goes
        on beating only while this is fresher than its hung timeout."""
        self._beat_at(OFF_PROGRESS)

    def progress(self) -> tuple[int, int]:
        """(counter, monotonic ns) of the last progress beat; (0, 0) before the first."""
        counter, ns = _APP_HB.unpack(self.buf[OFF_PROGRESS : OFF_PROGRESS + _APP_HB.size])
        return int(counter), int(ns)

    def write_agent_reason(self, code: int, seconds: float) -> None:
        """Why the heartbeat agent is not beating (0: it is), for the fault's detail."""
        self.buf[OFF_AGENT_WHY : OFF_AGENT_WHY + _AGENT_WHY.size] = _AGENT_WHY.pack(code, seconds)

    def agent_reason(self) -> tuple[int, float]:
        code, seconds = _AGENT_WHY.unpack(self.buf[OFF_AGENT_WHY : OFF_AGENT_WHY + _AGENT_WHY.size])
        return int(code), float(seconds)

    def _beat_at(self, offset: int) -> None:
        counter, _ = _APP_HB.unpack_from(self.buf, offset)  # only one process writes it
        # One 16-byte copy, not pack_into (which zero-fills first: the engine once read a
        # beat at time 0, an age of the whole uptime, and stopped a healthy session).
        self.buf[offset : offset + _APP_HB.size] = _APP_HB.pack(counter + 1, time.monotonic_ns())

    def status(self) -> EngineStatus:
        (_, tick, t_s, state, fault, fifo, locked, missed, p99, p999, mx, hb) = _STATUS.unpack(
            self.buf[OFF_STATUS : OFF_STATUS + _STATUS.size]
        )
        return EngineStatus(
            tick, t_s, state, fault, bool(fifo), bool(locked), missed, p99, p999, mx, hb
        )

    def telemetry_head(self) -> int:
        (head,) = _HEAD.unpack_from(self.buf, OFF_TELEM_HEAD)
        return int(head)

    def drain_telemetry(self, max_samples: int = 100_000) -> list[tuple[float, ...]]:
        """Every tick written since the last call, in order, each as (seq, *fields).

        Samples overwritten before they were read are counted in ``lost_samples``.
        """
        buf = self.buf
        head = self.telemetry_head()
        tail = self._telem_tail
        if head - tail > self.slots - 1:
            new_tail = head - (self.slots - 1)
            self.lost_samples += new_tail - tail
            tail = new_tail
        end = min(head, tail + max_samples)
        out: list[tuple[float, ...]] = []
        size = _TELEM.size
        slots = self.slots
        while tail < end:
            off = OFF_TELEM + (tail % slots) * size
            row = _TELEM.unpack_from(buf, off)
            # Re-read the slot's seq: if the writer lapped us mid-copy the row is torn.
            if row[0] != tail or _HEAD.unpack_from(buf, off)[0] != tail:
                self.lost_samples += 1
            else:
                out.append(row)
            tail += 1
        self._telem_tail = tail
        return out

    def recent_telemetry(self, n: int) -> npt.NDArray[np.float64]:
        """The last ``n`` samples as an (m, 1 + N_FIELDS) array, seq first, m ≤ n; rows the
        writer was overwriting are left out. Does not move the drain position (the
        recorder's); a copy, so no view of the block outlives the call."""
        head = self.telemetry_head()
        n = max(0, min(n, head, self.slots - 1))
        if n == 0:
            return np.empty((0, 1 + N_FIELDS))
        start = head - n
        ring = np.frombuffer(self.buf, _RING_DTYPE, count=self.slots, offset=OFF_TELEM)
        rows = ring[np.arange(start, head) % self.slots]  # fancy indexing copies
        del ring  # release the buffer export at once (the block must stay closable)
        good = rows["seq"] == np.arange(start, head)
        out = np.empty((int(good.sum()), 1 + N_FIELDS))
        out[:, 0] = rows["seq"][good]
        out[:, 1:] = rows["v"][good]
        return out

    def latest(self) -> tuple[float, ...] | None:
        head = self.telemetry_head()
        if head == 0:
            return None
        row = _TELEM.unpack_from(self.buf, OFF_TELEM + ((head - 1) % self.slots) * _TELEM.size)
        return row if row[0] == head - 1 else None
