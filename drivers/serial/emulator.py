"""A software I/O board on a pseudo-terminal (or any pyserial URL), with fault injection.

:class:`BoardEmulator` runs :class:`drivers.serial.board.BoardModel` in real time from its
own monotonic clock: it decodes what the host sends, answers HELLO, applies COMMANDs and
sends a STATE right after each applied COMMAND and otherwise every ``state_period_s``
(1 kHz) while a session is open, so a host commanding at 1 kHz gets one STATE per COMMAND.
It runs in a thread (``start``/``stop``, for tests) or in the calling thread
(``serve_forever``, for ``wheelsim emulator``). Faults (:data:`FAULTS`) are injected on the
wire (``link_drop``, ``silent``, ``corrupt``, ``truncate``, ``replay``) or in the board's
sensors (``encoder_stuck``, ``encoder_jump``, ``limit_switch``, ``estop``,
``torque_overreport``: the left drive reports :data:`OVERREPORT_NM`, a drive gone wrong).
"""

from __future__ import annotations

import collections
import contextlib
import os
import random
import select
import socket
import threading
import time
import tty
from typing import Any

from drivers.serial.board import WATCHDOG_S, BoardModel
from drivers.serial.protocol import PROTOCOL_VERSION, FrameDecoder, encode_state
from drivers.sim import SimRigConfig

FAULTS = (
    "link_drop",
    "silent",
    "corrupt",
    "truncate",
    "replay",
    "encoder_stuck",
    "encoder_jump",
    "limit_switch",
    "estop",
    "torque_overreport",
)
LINK_DROP_S = 0.3
"""Default length of a ``link_drop`` [s]: no frames out, input ignored. Six times the
board's 50 ms watchdog, so it trips even when this process loses 100–200 ms to a stall of
a virtual machine (stalls are not counted as the host's silence); 0.1 s let a stall hide
the drop from the watchdog."""
WIRE_FAULT_PROBABILITY = 0.05
"""Share of STATE frames hit by ``corrupt``, ``truncate`` or ``replay``: a noisy link the
loop must ride through (bad frames rejected, counted, never acted on). It was 0.3: then
runs of five lost STATEs (a truncated frame takes its neighbour with it) came every few
hundred ms, and the supervisor's 5-tick driver heartbeat rightly stopped the session — a
link that bad is a fault, not noise (seen in CI on 2026-12-21)."""
ENCODER_JUMP_COUNTS = 20_000
OVERREPORT_NM = 15.0
"""What ``torque_overreport`` makes the left drive report [N·m]: 1.5 × the host's default
hard limit (safety.torque_hard_limit_nm, 10 N·m)."""
LISTEN_TCP = "listen-tcp"
"""``url`` that makes the board listen on a free loopback TCP port (see ``path``)."""
_REPLAY_DEPTH = 16
STALL_S = 0.005
"""A loop pass that wakes this much later than it asked [s] means this process was not
scheduled (a busy or virtual machine): the board's watchdog does not count that time (see
:meth:`BoardModel.did_not_run`). 5 ms is far above a healthy wake-up and a tenth of the
watchdog."""


class _PtyTransport:
    """The master side of a fresh pty; the host opens :attr:`path` (the slave)."""

    def __init__(self) -> None:
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo, no line discipline, before the host opens it
        os.set_blocking(self._master, False)
        self.path = os.ttyname(self._slave)

    def read(self, wait_s: float) -> bytes:
        ready, _, _ = select.select([self._master], [], [], max(wait_s, 0.0))
        if not ready:
            return b""
        try:
            return os.read(self._master, 4096)
        except (BlockingIOError, OSError):  # EIO while no one holds the slave
            return b""

    def write(self, data: bytes) -> bool:
        try:
            return os.write(self._master, data) == len(data)
        except (BlockingIOError, OSError):
            return False  # the host does not drain: drop, as a UART FIFO would

    def close(self) -> None:
        for fd in (self._master, self._slave):
            with contextlib.suppress(OSError):
                os.close(fd)


class _TcpTransport:
    """A TCP listener on loopback; the host opens :attr:`path` (``socket://127.0.0.1:PORT``).

    A pty's bytes cross the kernel through the tty flip buffer, which a kernel worker
    thread of ordinary priority moves: with both cores busy with ordinary work (CFS), that
    worker waited up to 7 ms while board and host ran on time at SCHED_FIFO, and the
    host's 5-tick driver heartbeat rightly stopped the session (20 s with stress-ng --cpu 2:
    runs of 4–7 ticks without a STATE). A loopback TCP segment is delivered in the
    sender's own context, so the link is as punctual as its two ends. A newer connection
    replaces the current one, as re-opening a port would."""

    def __init__(self, host: str = "127.0.0.1", port: int = 0) -> None:
        self._listener = socket.create_server((host, port))
        self._listener.setblocking(False)
        self._conn: socket.socket | None = None
        self.path = f"socket://{host}:{self._listener.getsockname()[1]}"

    def _accept(self) -> None:
        try:
            conn, _ = self._listener.accept()
        except (BlockingIOError, OSError):
            return
        conn.setblocking(False)
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        if self._conn is not None:
            self._conn.close()
        self._conn = conn

    def read(self, wait_s: float) -> bytes:
        watched = [self._listener] if self._conn is None else [self._conn, self._listener]
        ready, _, _ = select.select(watched, [], [], max(wait_s, 0.0))
        if self._listener in ready:
            self._accept()
            return b""
        conn = self._conn
        if conn is None or conn not in ready:
            return b""
        try:
            data = conn.recv(4096)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError:
            data = b""
        if not data:  # the host closed its end
            conn.close()
            self._conn = None
        return data

    def write(self, data: bytes) -> bool:
        conn = self._conn
        if conn is None:
            return False
        try:
            return conn.send(data) == len(data)
        except (BlockingIOError, OSError):
            return False  # the host does not drain: drop, as a UART FIFO would

    def close(self) -> None:
        if self._conn is not None:
            self._conn.close()
        self._listener.close()


class _UrlTransport:
    """Any ``serial.serial_for_url`` URL (a USB-serial adapter, ``socket://`` …)."""

    def __init__(self, url: str, baudrate: int) -> None:
        import serial

        self.path = url
        self._port: Any = serial.serial_for_url(url, baudrate=baudrate, timeout=0.0005)
        self._errors: tuple[type[BaseException], ...] = (serial.SerialException, OSError)

    def read(self, wait_s: float) -> bytes:
        port = self._port
        port.timeout = min(max(wait_s, 0.0), 0.01)
        try:
            first: bytes = port.read(1)
            waiting = port.in_waiting if first else 0
            return first + port.read(waiting) if waiting else first
        except self._errors:
            time.sleep(0.001)
            return b""

    def write(self, data: bytes) -> bool:
        try:
            self._port.write(data)
            return True
        except self._errors:
            return False

    def close(self) -> None:
        self._port.close()


class BoardEmulator:
    """The I/O board in software; ``path`` is what the host opens.

    Parameters
    ----------
    url:
        ``None`` for a new pseudo-terminal, :data:`LISTEN_TCP` to listen on a free loopback
        TCP port (the host opens ``socket://…``; punctual on a busy machine, see
        :class:`_TcpTransport`), else a pyserial URL the board side opens.
    fault:
        A fault from :data:`FAULTS` active from the start (see :meth:`inject_fault`).
    seed:
        Seeds the plant's noise and the wire faults' choices.
    """

    def __init__(
        self,
        url: str | None = None,
        *,
        actuator_count: int = 2,
        seed: int = 0,
        fault: str | None = None,
        sim_config: SimRigConfig | None = None,
        state_period_s: float = 0.001,
        baudrate: int = 2_000_000,
        version: int = PROTOCOL_VERSION,
        watchdog_s: float = WATCHDOG_S,
    ) -> None:
        config = sim_config if sim_config is not None else SimRigConfig(seed=seed)
        self.board = BoardModel(actuator_count, config, version=version, watchdog_s=watchdog_s)
        self.state_period_s = state_period_s
        self._transport: _PtyTransport | _TcpTransport | _UrlTransport
        if url is None:
            self._transport = _PtyTransport()
        elif url == LISTEN_TCP:
            self._transport = _TcpTransport()
        else:
            self._transport = _UrlTransport(url, baudrate)
        self.path = self._transport.path
        self._decoder = FrameDecoder()
        self._rng = random.Random(seed)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._t0 = time.monotonic()
        self._next_state_s = 0.0
        self._poll_end_s = 0.0
        self._faults: dict[str, float] = {}  # name → until [s on our clock], inf = for good
        self._history: collections.deque[bytes] = collections.deque(maxlen=_REPLAY_DEPTH)
        self.counts = dict.fromkeys(
            ("states_sent", "tx_dropped", "rx_ignored", "corrupted", "truncated", "replayed"), 0
        )
        if fault is not None:
            self.inject_fault(fault)

    # ------------------------------------------------------------------- control
    def now_s(self) -> float:
        """The board's clock [s] (since construction)."""
        return time.monotonic() - self._t0

    def inject_fault(self, name: str, duration_s: float | None = None) -> None:
        """Turn fault ``name`` on, for ``duration_s`` [s] or for good (``link_drop``: 0.1 s)."""
        if name not in FAULTS:
            raise ValueError(f"unknown fault {name!r}; known: {', '.join(FAULTS)}")
        if duration_s is None:
            duration_s = LINK_DROP_S if name == "link_drop" else float("inf")
        with self._lock:
            self._faults[name] = self.now_s() + duration_s
            board = self.board
            if name == "encoder_jump":
                board.encoder_offset_counts += ENCODER_JUMP_COUNTS
            elif name == "encoder_stuck":
                board.encoder_stuck = True
            elif name == "limit_switch":
                board.forced_limit_flags |= 2  # actuator 0's upper switch
            elif name == "estop":
                board.estop_pressed = True
            elif name == "torque_overreport":
                board.torque_overreport_nm = OVERREPORT_NM

    def clear_fault(self, name: str | None = None) -> None:
        """Clear one fault, or all; a jump already taken stays in the counts."""
        with self._lock:
            for key in [name] if name is not None else list(self._faults):
                self._faults.pop(key, None)
                if key == "encoder_stuck":
                    self.board.encoder_stuck = False
                elif key == "limit_switch":
                    self.board.forced_limit_flags = 0
                elif key == "estop":
                    self.board.estop_pressed = False
                elif key == "torque_overreport":
                    self.board.torque_overreport_nm = 0.0

    def set_estop(self, pressed: bool) -> None:
        """The hardware e-stop input."""
        if pressed:
            self.inject_fault("estop")
        else:
            self.clear_fault("estop")

    def apply_hand_torque_nm(self, left_nm: float, right_nm: float) -> None:
        """The rider's hand-rim torques on the emulated rollers [N·m]."""
        with self._lock:
            self.board.plant.apply_hand_torque_nm(left_nm, right_nm)

    @property
    def faults(self) -> tuple[str, ...]:
        return tuple(sorted(self._faults))

    @property
    def motor_torque_nm(self) -> tuple[float, float]:
        """What the emulated drives produce now [N·m] (ground truth for tests)."""
        with self._lock:
            return self.board.motor_torque_nm

    # ---------------------------------------------------------------------- loop
    def _active(self, name: str, now_s: float) -> bool:
        until = self._faults.get(name)
        if until is None:
            return False
        if now_s >= until:
            del self._faults[name]
            return False
        return True

    def _send(self, data: bytes, now_s: float, is_state: bool) -> None:
        if self._active("silent", now_s) or self._active("link_drop", now_s):
            self.counts["tx_dropped"] += 1
            return
        rng = self._rng
        if is_state:
            if self._active("corrupt", now_s) and rng.random() < WIRE_FAULT_PROBABILITY:
                bit = rng.randrange(8 * (len(data) - 1))
                flipped = bytearray(data)
                flipped[bit // 8] ^= 1 << (bit % 8)
                data = bytes(flipped)
                self.counts["corrupted"] += 1
            elif self._active("truncate", now_s) and rng.random() < WIRE_FAULT_PROBABILITY:
                data = data[: rng.randrange(1, len(data) - 1)]  # delimiter lost too
                self.counts["truncated"] += 1
            self._history.append(data)
        if not self._transport.write(data):
            self.counts["tx_dropped"] += 1
        if (
            is_state
            and self._active("replay", now_s)
            and len(self._history) > 2
            and rng.random() < WIRE_FAULT_PROBABILITY
        ):
            self._transport.write(self._history[rng.randrange(len(self._history) - 1)])
            self.counts["replayed"] += 1

    def _send_state(self, now_s: float) -> None:
        self._send(encode_state(self.board.state(int(now_s * 1e6))), now_s, True)
        self.counts["states_sent"] += 1

    def poll(self, wait_s: float) -> None:
        """One pass of the loop: wait ≤ ``wait_s`` [s] for input, act on it, send what is due."""
        wait_s = max(wait_s, 0.0)
        data = self._transport.read(wait_s)
        with self._lock:
            now = self.now_s()
            board = self.board
            late_s = now - self._poll_end_s - wait_s
            if late_s > STALL_S:
                board.did_not_run(late_s)
            if data:
                if self._active("silent", now) or self._active("link_drop", now):
                    self.counts["rx_ignored"] += 1
                else:
                    applied = board.counts
                    for frame in self._decoder.feed(data):
                        before = applied["commands_applied"]
                        reply = board.handle(frame, now)
                        if reply is not None:
                            self._send(reply, now, False)
                        elif applied["commands_applied"] != before:
                            self._send_state(now)  # the COMMAND was applied: answer at once
                            self._next_state_s = now + self.state_period_s
            if now >= self._next_state_s:
                board.step(now)
                if board.session:
                    self._send_state(now)
                self._next_state_s += self.state_period_s
                if self._next_state_s < now:  # we fell behind: skip, do not burst
                    self._next_state_s = now + self.state_period_s
            self._poll_end_s = self.now_s()

    def serve_forever(self, stop: threading.Event | None = None) -> None:
        """Run the board until ``stop`` (or :meth:`stop`) is set."""
        event = stop if stop is not None else self._stop
        self._next_state_s = self._poll_end_s = self.now_s()
        while not event.is_set() and not self._stop.is_set():
            self.poll(self._next_state_s - self.now_s())

    def start(self) -> BoardEmulator:
        """Run in a daemon thread; :meth:`stop` joins it."""
        if self._thread is None:
            self._thread = threading.Thread(target=self.serve_forever, name="board-emulator")
            self._thread.daemon = True
            self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the loop, join the thread, release the port (idempotent)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        self._transport.close()

    def __enter__(self) -> BoardEmulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def decoder_counts(self) -> dict[str, int]:
        return self._decoder.counters()
