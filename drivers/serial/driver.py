"""The rig behind the I/O board on a serial link, as a :class:`drivers.base.RigDriver`.

:class:`SerialRigDriver` opens any pyserial URL (a device path, a pty, ``socket://`` …)
through ``serial.serial_for_url`` with ``timeout=0``, so no read ever blocks, shakes hands
(HELLO → HELLO_ACK, bounded in time, refusing a protocol-version or actuator-count mismatch
with one clear error), and then turns each ``read`` into a drain of the bytes waiting, a
decode, and a :class:`RigSensors` built from the newest valid STATE. Frames that fail a check,
or arrive out of sequence, are counted and never acted on; ``fault`` is ``link_lost`` when no
valid STATE has arrived for ``link_timeout_s``. ``write`` sanitises and clamps the command
before it is framed. The protocol itself is pure code in :mod:`drivers.serial.protocol`.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable
from typing import Any

import serial

from drivers.base import RigCommand, RigSensors
from drivers.serial.protocol import (
    BOARD_FAULTS,
    EN_ACTUATORS,
    EN_MOTORS,
    ERR_BAD_VERSION,
    ERROR_CODES,
    PROTOCOL_VERSION,
    RESYNC_RUN,
    SEQ_GAP,
    SEQ_MODULUS,
    SEQ_OK,
    SEQ_RESYNC,
    ST_ESTOP,
    ErrorFrame,
    FrameDecoder,
    HelloAck,
    SequenceTracker,
    State,
    encode_command,
    encode_hello,
)

DEFAULT_BAUDRATE = 2_000_000
"""A STATE of ~50 bytes at 1 kHz needs ~0.5 Mbit/s with start/stop bits; 2 Mbaud leaves room."""
_READ_CHUNK = 4096
_HELLO_RETRY_S = 0.1
_new_record = tuple.__new__
PHASE_GAIN = 1.0 / 256.0
"""Share of each fresh sample's (caller's time − board time) that moves the usual phase
between the caller's ticks and the board's samples: a mean over ~0.26 s at 1 kHz."""
PHASE_RESET_S = 0.05
"""A fresh sample whose phase is this far from the usual one (a restarted clock: the
board rebooted, or the caller's time jumped) restarts the usual phase from it. It was
5 ms, when the engine's tick clock fell behind real time by every stall; dated in real
time now, the phase moves that far only when a sample arrives late, and restarting it then
dated a late sample as of the tick: 3 ms of roller motion between two samples dated
0.5 ms apart latched `encoder_jump` in a calibration sweep."""
_BOARD_FAULT_NAMES = {
    code: (f"board_{name}" if name else "") for code, name in BOARD_FAULTS.items()
}


class SerialLinkError(RuntimeError):
    """The port could not be opened, or the board did not answer in time."""


class SerialProtocolError(RuntimeError):
    """The board answered, but speaks another protocol version or has other actuators."""


class SerialRigDriver:
    """The I/O board over a serial link (see ``docs/serial-protocol.md``).

    Parameters
    ----------
    url:
        Anything ``serial.serial_for_url`` opens: ``/dev/ttyACM0``, a pty path, ``loop://``.
    actuator_count:
        Platform actuators the host expects; the board's HELLO_ACK must agree.
    link_timeout_s:
        With no valid STATE for this long [s], ``fault`` reads ``link_lost``.
    torque_limit_nm, stroke_m:
        Commands are clamped to ±``torque_limit_nm`` [N·m] and to ``stroke_m`` [m].
    clock:
        Monotonic clock [s] for the link timeout (the loop's ``t_s`` may be simulated).
    """

    name = "serial"

    def __init__(
        self,
        url: str,
        baudrate: int = DEFAULT_BAUDRATE,
        actuator_count: int = 2,
        link_timeout_s: float = 0.020,
        hello_timeout_s: float = 0.5,
        write_timeout_s: float = 0.005,
        torque_limit_nm: float = 8.0,
        stroke_m: tuple[float, float] = (0.0, 0.152),
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not 1 <= actuator_count <= 3:
            raise ValueError(f"serial: actuator_count must be 1..3, got {actuator_count}")
        for label, value in (
            ("link_timeout_s", link_timeout_s),
            ("hello_timeout_s", hello_timeout_s),
            ("torque_limit_nm", torque_limit_nm),
        ):
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"serial: {label} must be finite and positive, got {value!r}")
        lo, hi = stroke_m
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ValueError(f"serial: stroke_m must be finite (low, high), got {stroke_m!r}")
        self.url = url
        self.actuator_count = actuator_count
        self.link_timeout_s = float(link_timeout_s)
        self._limit_nm = float(torque_limit_nm)
        self._stroke_lo, self._stroke_hi = float(lo), float(hi)
        self._clock = clock
        self._decoder = FrameDecoder()
        self._tracker = SequenceTracker()
        self._seq = 0
        self._state: State | None = None
        self._state_at_s = -math.inf
        self._phase_s = math.nan  # the usual (caller's time − board time) of a fresh sample
        self._phase_seq = -1  # the STATE that last moved it
        self._port_error = ""
        self._closed = False
        self.board_id = 0
        self.board_version = 0
        self.last_error = ""
        """The latest ERROR frame from the board, as ``code: detail``."""
        self._counts = dict.fromkeys(
            (
                "stale",
                "unexpected",
                "board_errors",
                "rejected_commands",
                "clamped_commands",
                "commands_sent",
                "write_errors",
                "read_errors",
                "link_lost_events",
                "time_resyncs",
            ),
            0,
        )
        self._time_rejects = 0  # STATEs in a row refused for an older board time
        self._link_was_lost = False
        try:
            self._port: Any = serial.serial_for_url(
                url, baudrate=baudrate, timeout=0, write_timeout=write_timeout_s
            )
        except (serial.SerialException, OSError, ValueError) as exc:
            raise SerialLinkError(f"serial: cannot open {url!r}: {exc}") from None
        try:
            self._handshake(float(hello_timeout_s))
        except (serial.SerialException, OSError) as exc:
            self._port.close()
            raise SerialLinkError(f"serial: link to {url!r} failed during HELLO: {exc}") from None
        except BaseException:
            self._port.close()
            raise

    # ------------------------------------------------------------------ handshake
    def _next_seq(self) -> int:
        self._seq = (self._seq + 1) % SEQ_MODULUS
        return self._seq

    def _handshake(self, timeout_s: float) -> None:
        """HELLO until a matching HELLO_ACK, then wait for the first STATE, all in time."""
        start = self._clock()
        deadline = start + timeout_s
        hello_seq = -1
        next_hello = start
        acked = False
        while True:
            now = self._clock()
            if now >= deadline:
                what = "a first STATE" if acked else "a HELLO_ACK"
                raise SerialLinkError(
                    f"serial: no answer from the board at {self.url!r}: {what} did not arrive "
                    f"within {timeout_s:g} s (is the board powered and the port right?)"
                )
            if not acked and now >= next_hello:
                hello_seq = self._next_seq()
                try:
                    self._port.write(encode_hello(hello_seq))
                except serial.SerialTimeoutException:
                    # pyserial raises this when the write outlasts write_timeout even if it
                    # completed (a preempted thread): count it, the retry covers a real loss.
                    self._counts["write_errors"] += 1
                next_hello = now + _HELLO_RETRY_S
            for frame in self._decoder.feed(self._port.read(_READ_CHUNK)):
                if isinstance(frame, HelloAck) and frame.echo_seq == hello_seq:
                    self._check_ack(frame)
                    acked = True
                elif isinstance(frame, ErrorFrame) and frame.code == ERR_BAD_VERSION:
                    raise SerialProtocolError(
                        f"serial: the board refused protocol v{PROTOCOL_VERSION}: {frame.detail}"
                    )
                elif acked and isinstance(frame, State):
                    self._accept(frame, self._clock())
                    return
            time.sleep(0.0005)

    def _check_ack(self, ack: HelloAck) -> None:
        if ack.version != PROTOCOL_VERSION:
            raise SerialProtocolError(
                f"serial: the board speaks protocol v{ack.version}, this host v{PROTOCOL_VERSION}"
            )
        if ack.actuator_count != self.actuator_count:
            raise SerialProtocolError(
                f"serial: the board has {ack.actuator_count} actuators, "
                f"the host is configured for {self.actuator_count}"
            )
        self.board_id = ack.board_id
        self.board_version = ack.version

    # --------------------------------------------------------------------- intake
    def _accept(self, state: State, now_s: float) -> None:
        verdict = self._tracker.check(state.seq)
        if verdict is not SEQ_OK and verdict is not SEQ_GAP and verdict is not SEQ_RESYNC:
            self._counts["stale"] += 1  # duplicate, old or far: never acted on
            return
        prev = self._state
        older = prev is not None and state.board_time_us <= prev.board_time_us
        if older and verdict is not SEQ_RESYNC:
            # Newer number, older sample: not trusted — unless RESYNC_RUN come in a row,
            # when the sample we hold is the odd one (a board clock that leapt, or a
            # forged time) and holding on to it would stall the link for good.
            self._time_rejects += 1
            if self._time_rejects < RESYNC_RUN:
                self._counts["stale"] += 1
                return
            self._counts["time_resyncs"] += 1
        self._time_rejects = 0
        if len(state.positions_m) != self.actuator_count:
            self._counts["unexpected"] += 1
            return
        self._state = state
        self._state_at_s = now_s

    def _drain(self) -> None:
        port = self._port
        feed = self._decoder.feed
        clock = self._clock
        while True:
            data = port.read(_READ_CHUNK)
            if not data:
                return
            now = clock()  # after the read: these bytes had arrived by now
            for frame in feed(data):
                if type(frame) is State:
                    self._accept(frame, now)
                elif type(frame) is ErrorFrame:
                    self._counts["board_errors"] += 1
                    self.last_error = f"{ERROR_CODES[frame.code]}: {frame.detail}"
                elif type(frame) is not HelloAck:
                    self._counts["unexpected"] += 1
            if len(data) < _READ_CHUNK:
                return

    # ------------------------------------------------------------------ RigDriver
    def read(self, t_s: float) -> RigSensors:
        """Drain the port (never blocks) and report the newest valid STATE at ``t_s`` [s].

        ``t_s`` is the caller's time of this tick. The sample's own time is reported on the
        caller's clock as the board's time plus the *usual* phase between the two clocks (a
        slow mean of t_s − board time over fresh samples, :data:`PHASE_GAIN`): a sample
        taken earlier or later than usual relative to the tick — the board's own 1 kHz
        STATE when a COMMAND came late, one STATE not yet arrived — is reported that much
        earlier or later than ``t_s``, to the board's µs, and a stale one a tick older per
        tick. The usual delay itself is not in it (a sample's time is ``t_s`` on average):
        no host clock can tell transport from waiting in the port's buffer. Both the
        calibration's fit and the observer need only these deviations; an estimate of
        the transport delay from the least (arrival − board time) jumped by 0.15 ms
        whenever a frame happened to be read the moment it arrived, and a rendered rim
        felt each jump as a force spike (docs/serial-protocol.md)."""
        if not self._port_error and not self._closed:
            try:
                self._drain()
            except (serial.SerialException, OSError) as exc:
                self._counts["read_errors"] += 1
                self._port_error = f"port_error: {exc}"
        state = self._state
        assert state is not None  # the handshake returns only after a first STATE
        if self._port_error:
            fault = "port_error"
        elif self._clock() - self._state_at_s > self.link_timeout_s:
            fault = "link_lost"
            if not self._link_was_lost:
                self._link_was_lost = True
                self._counts["link_lost_events"] += 1
        else:
            fault = _BOARD_FAULT_NAMES[state.fault_code]
            self._link_was_lost = False
        board_s = state.board_time_us * 1e-6
        if state.seq != self._phase_seq:  # a fresh sample moves the usual phase
            self._phase_seq = state.seq
            phase = t_s - board_s
            usual = self._phase_s
            if usual == usual and -PHASE_RESET_S < phase - usual < PHASE_RESET_S:
                self._phase_s = usual + PHASE_GAIN * (phase - usual)
            elif math.isfinite(phase):  # the first sample, or a clock that jumped
                self._phase_s = phase
        sample_t_s = board_s + self._phase_s
        return _new_record(
            RigSensors,
            (
                sample_t_s,
                state.encoder_left_counts,
                state.encoder_right_counts,
                state.torque_left_nm,
                state.torque_right_nm,
                bool(state.status & ST_ESTOP),
                fault,
                state.positions_m,
                state.limit_flags,
                state.zero_flags,
                state.seq,
            ),
        )

    def write(self, command: RigCommand) -> None:
        """Send a COMMAND: non-finite torques go out as 0 (counted), set-points clamped."""
        left, right, setpoints = command
        lim = self._limit_nm
        if not (-math.inf < left < math.inf and -math.inf < right < math.inf):
            self._counts["rejected_commands"] += 1
            left = left if math.isfinite(left) else 0.0
            right = right if math.isfinite(right) else 0.0
        if not (-lim <= left <= lim and -lim <= right <= lim):
            self._counts["clamped_commands"] += 1
            left = min(max(left, -lim), lim)
            right = min(max(right, -lim), lim)
        enable = EN_MOTORS
        if setpoints:
            if len(setpoints) != self.actuator_count or not all(
                math.isfinite(x) for x in setpoints
            ):
                self._counts["rejected_commands"] += 1
                setpoints = ()  # hold where they are
            else:
                lo, hi = self._stroke_lo, self._stroke_hi
                setpoints = tuple(lo if x < lo else (hi if x > hi else x) for x in setpoints)
                enable |= EN_ACTUATORS
        self._send(left, right, setpoints, enable)

    def _send(
        self,
        left: float,
        right: float,
        setpoints: tuple[float, ...],
        enable: int,
        even_after_error: bool = False,
    ) -> None:
        if self._closed or (self._port_error and not even_after_error):
            return
        beat_ms = int(self._clock() * 1000.0) % SEQ_MODULUS
        frame = encode_command(self._next_seq(), left, right, setpoints, enable, beat_ms)
        try:
            self._port.write(frame)
            self._counts["commands_sent"] += 1
        except (serial.SerialException, OSError) as exc:  # includes SerialTimeoutException
            self._counts["write_errors"] += 1
            if not isinstance(exc, serial.SerialTimeoutException):
                self._port_error = f"port_error: {exc}"

    def safe_stop(self) -> None:
        """Send bridges-off, actuators-hold at once; idempotent and never raises.

        Tried even after a port error: a failed read does not mean the write path is gone,
        and a motors-off frame that gets through beats waiting for the board's watchdog."""
        try:
            self._send(0.0, 0.0, (), 0, even_after_error=True)
        except Exception:  # the port may be gone; the board watchdog covers that case
            self._counts["write_errors"] += 1

    def close(self) -> None:
        """Stop the motors, then release the port (idempotent)."""
        if self._closed:
            return
        self.safe_stop()
        self._closed = True
        with contextlib.suppress(Exception):
            self._port.flush()
        with contextlib.suppress(Exception):
            self._port.close()

    # ---------------------------------------------------------------- diagnostics
    @property
    def rejected_commands(self) -> int:
        """Commands with a non-finite (or mis-sized) field, sent as safe values instead."""
        return self._counts["rejected_commands"]

    @property
    def command_seq(self) -> int:
        """Sequence number of the latest frame the host sent."""
        return self._seq

    @property
    def echo_seq(self) -> int:
        """The latest host COMMAND seq the board says it applied (from the newest STATE)."""
        return 0 if self._state is None else self._state.echo_seq

    @property
    def last_state_s(self) -> float:
        """When the newest valid STATE arrived, on the driver's clock [s]."""
        return self._state_at_s

    @property
    def board_time_us(self) -> int:
        return 0 if self._state is None else self._state.board_time_us

    @property
    def stats(self) -> dict[str, int]:
        """Link counters: decoder rejects by reason, sequence gaps, commands and errors."""
        out = self._decoder.counters()
        out["dropped_seq"] = self._tracker.dropped
        out["duplicates"] = self._tracker.duplicates
        out["far_seq"] = self._tracker.far
        out["seq_resyncs"] = self._tracker.resyncs
        out.update(self._counts)
        return out
