"""The I/O board's wire protocol as pure code: frames in, bytes out, and bytes in, frames out.

Nothing here does I/O, so every property of the framing can be tested by feeding buffers
(split, joined, truncated, corrupted). A frame on the wire is ``COBS(body + CRC16) 0x00``:
the body starts with ``type u8, seq u32`` and is little-endian throughout, the CRC is
CRC-16/CCITT-FALSE (``binascii.crc_hqx(body, 0xFFFF)``) and the 0x00 delimiter gives resync
after any loss. :class:`FrameDecoder` never raises on garbage: it returns the frames that
passed every check and counts the rejected ones by reason, with a bounded buffer.
:class:`SequenceTracker` classifies sequence numbers (ok / gap / duplicate / old) with
32-bit wrap-around. The layout is specified in ``docs/serial-protocol.md``.
"""

from __future__ import annotations

import struct
from typing import NamedTuple

from drivers.serial.framing import FrameError, seal, unseal
from drivers.serial.sequence import (
    MAX_JUMP,
    RESYNC_RUN,
    SEQ_DUPLICATE,
    SEQ_FAR,
    SEQ_GAP,
    SEQ_MODULUS,
    SEQ_OK,
    SEQ_OLD,
    SEQ_RESYNC,
    SequenceTracker,
)

PROTOCOL_VERSION = 1
MAX_ACTUATORS = 3
MAX_TORQUE_NM = 1000.0
"""Sanity bound of a torque field on the wire [N·m]; the real limits are configured."""
MAX_POSITION_M = 1.0
"""Sanity bound of an actuator position or set-point field on the wire [m]."""
MAX_DETAIL_BYTES = 64
MAX_BODY_BYTES = 96
"""Room for body + CRC of any valid frame (the largest, a 3-actuator STATE, is 50 + 2)."""
MAX_ENCODED_BYTES = MAX_BODY_BYTES + MAX_BODY_BYTES // 254 + 2
"""Longest COBS run a decoder buffers before discarding it as oversize."""

# Frame types: host → board below 0x80, board → host from 0x80.
T_HELLO = 0x01
T_COMMAND = 0x02
T_HELLO_ACK = 0x81
T_STATE = 0x82
T_ERROR = 0x83

# COMMAND enable flags.
EN_MOTORS = 0x01
"""Drive bridges enabled; clear = bridges off, torque zero at once."""
EN_ACTUATORS = 0x02
"""Actuators follow the set-points; clear = hold where they are."""
_EN_ALL = EN_MOTORS | EN_ACTUATORS

# STATE status bits.
ST_ESTOP = 0x01
"""Hardware e-stop input pressed (the board has cut the drives)."""
ST_MOTORS_ON = 0x02
"""Drive bridges are enabled."""
_ST_ALL = ST_ESTOP | ST_MOTORS_ON

BOARD_FAULTS = {0: "", 1: "watchdog", 2: "overcurrent", 3: "overtemperature", 4: "internal"}
"""Board fault codes in STATE and their names (the driver reports ``board_<name>``)."""
FAULT_WATCHDOG = 1

ERROR_CODES = {
    1: "bad_version",
    2: "not_ready",
    3: "bad_actuator_count",
    4: "bad_value",
    5: "bad_frame",
}
"""ERROR frame codes (board → host)."""
ERR_BAD_VERSION, ERR_NOT_READY, ERR_BAD_ACTUATOR_COUNT, ERR_BAD_VALUE, ERR_BAD_FRAME = 1, 2, 3, 4, 5

_HEAD = struct.Struct("<BI")  # type, seq
_HELLO = struct.Struct("<BIH")  # + version
_HELLO_ACK = struct.Struct("<BIIHBI")  # + echo_seq, version, actuator_count, board_id
_COMMAND = struct.Struct("<BIIBBff")  # + heartbeat_ms, enable, n, torque L, R
_STATE = struct.Struct("<BIIQiiffBBBBB")  # + echo, time_us, enc L/R, torque L/R, flags, n
_ERROR = struct.Struct("<BIIBB")  # + echo_seq, code, detail_len
_F32S = tuple(struct.Struct(f"<{n}f") for n in range(MAX_ACTUATORS + 1))


class Hello(NamedTuple):
    """Host → board: open a session speaking ``version``."""

    seq: int
    version: int


class HelloAck(NamedTuple):
    """Board → host: the board's protocol version, actuator count and id."""

    seq: int
    echo_seq: int
    version: int
    actuator_count: int
    board_id: int


class Command(NamedTuple):
    """Host → board: motor torques [N·m], actuator set-points [m], enable flags, heartbeat."""

    seq: int
    heartbeat_ms: int
    enable: int
    torque_left_nm: float
    torque_right_nm: float
    setpoints_m: tuple[float, ...]


class State(NamedTuple):
    """Board → host: one sample of everything the board measures."""

    seq: int
    echo_seq: int
    board_time_us: int
    encoder_left_counts: int
    encoder_right_counts: int
    torque_left_nm: float
    torque_right_nm: float
    limit_flags: int
    zero_flags: int
    status: int
    fault_code: int
    positions_m: tuple[float, ...]


class ErrorFrame(NamedTuple):
    """Board → host: the board refused something (``code`` in :data:`ERROR_CODES`)."""

    seq: int
    echo_seq: int
    code: int
    detail: str


Frame = Hello | HelloAck | Command | State | ErrorFrame


# ----------------------------------------------------------------------------- encode
def _finite_f32s(values: tuple[float, ...], bound: float, what: str) -> None:
    for v in values:
        if not -bound <= v <= bound:  # also false for NaN
            raise ValueError(f"{what} {v!r} is not finite or beyond ±{bound:g}")


def encode_hello(seq: int, version: int = PROTOCOL_VERSION) -> bytes:
    return seal(_HELLO.pack(T_HELLO, seq % SEQ_MODULUS, version))


def encode_hello_ack(
    seq: int, echo_seq: int, actuator_count: int, board_id: int, version: int = PROTOCOL_VERSION
) -> bytes:
    return seal(
        _HELLO_ACK.pack(T_HELLO_ACK, seq % SEQ_MODULUS, echo_seq, version, actuator_count, board_id)
    )


def encode_command(
    seq: int,
    torque_left_nm: float,
    torque_right_nm: float,
    setpoints_m: tuple[float, ...] = (),
    enable: int = _EN_ALL,
    heartbeat_ms: int = 0,
) -> bytes:
    """A COMMAND frame; raises ``ValueError`` on non-finite or out-of-bound fields."""
    _finite_f32s((torque_left_nm, torque_right_nm), MAX_TORQUE_NM, "torque [N·m]")
    _finite_f32s(setpoints_m, MAX_POSITION_M, "set-point [m]")
    n = len(setpoints_m)
    if n > MAX_ACTUATORS:
        raise ValueError(f"{n} set-points; the protocol carries at most {MAX_ACTUATORS}")
    head = _COMMAND.pack(
        T_COMMAND,
        seq % SEQ_MODULUS,
        heartbeat_ms % SEQ_MODULUS,
        enable,
        n,
        torque_left_nm,
        torque_right_nm,
    )
    return seal(head + _F32S[n].pack(*setpoints_m))


def encode_state(state: State) -> bytes:
    """A STATE frame from a :class:`State` (the board side, and tests)."""
    n = len(state.positions_m)
    head = _STATE.pack(
        T_STATE,
        state.seq % SEQ_MODULUS,
        state.echo_seq % SEQ_MODULUS,
        state.board_time_us,
        state.encoder_left_counts,
        state.encoder_right_counts,
        state.torque_left_nm,
        state.torque_right_nm,
        state.limit_flags,
        state.zero_flags,
        state.status,
        state.fault_code,
        n,
    )
    return seal(head + _F32S[n].pack(*state.positions_m))


def encode_error(seq: int, echo_seq: int, code: int, detail: str = "") -> bytes:
    raw = detail.encode("ascii", "replace")[:MAX_DETAIL_BYTES]
    return seal(_ERROR.pack(T_ERROR, seq % SEQ_MODULUS, echo_seq, code, len(raw)) + raw)


# ----------------------------------------------------------------------------- decode
def _need(body: bytes, size: int, what: str) -> None:
    if len(body) != size:
        raise FrameError("malformed", f"{what} frame is {len(body)} bytes, expected {size}")


def _check_f32s(values: tuple[float, ...], bound: float, what: str) -> None:
    for v in values:
        if not -bound <= v <= bound:
            raise FrameError("bad_value", f"{what} {v!r} is not finite or beyond ±{bound:g}")


def _decode_body(body: bytes) -> Frame:
    kind = body[0]
    if kind == T_STATE:
        fixed = _STATE.size
        if len(body) < fixed:
            raise FrameError("malformed", f"STATE frame is {len(body)} bytes, at least {fixed}")
        (_, seq, echo, t_us, enc_l, enc_r, tq_l, tq_r, lim, zero, status, fault, n) = (
            _STATE.unpack_from(body)
        )
        if not 1 <= n <= MAX_ACTUATORS:
            raise FrameError("bad_value", f"STATE actuator count {n} not in 1..{MAX_ACTUATORS}")
        _need(body, fixed + 4 * n, "STATE")
        pos: tuple[float, ...] = _F32S[n].unpack_from(body, fixed)
        _check_f32s((tq_l, tq_r), MAX_TORQUE_NM, "STATE torque [N·m]")
        _check_f32s(pos, MAX_POSITION_M, "STATE position [m]")
        if lim >> (2 * n) or zero >> n or status & ~_ST_ALL:
            raise FrameError("bad_value", "STATE flag bits set beyond the actuator count")
        if fault not in BOARD_FAULTS:
            raise FrameError("bad_value", f"STATE fault code {fault} unknown")
        return State(seq, echo, t_us, enc_l, enc_r, tq_l, tq_r, lim, zero, status, fault, pos)
    if kind == T_COMMAND:
        fixed = _COMMAND.size
        if len(body) < fixed:
            raise FrameError("malformed", f"COMMAND frame is {len(body)} bytes, at least {fixed}")
        _, seq, beat, enable, n, tq_l, tq_r = _COMMAND.unpack_from(body)
        if n > MAX_ACTUATORS:
            raise FrameError("bad_value", f"COMMAND set-point count {n} > {MAX_ACTUATORS}")
        _need(body, fixed + 4 * n, "COMMAND")
        sp: tuple[float, ...] = _F32S[n].unpack_from(body, fixed)
        _check_f32s((tq_l, tq_r), MAX_TORQUE_NM, "COMMAND torque [N·m]")
        _check_f32s(sp, MAX_POSITION_M, "COMMAND set-point [m]")
        if enable & ~_EN_ALL:
            raise FrameError("bad_value", f"COMMAND enable flags {enable:#x} unknown")
        return Command(seq, beat, enable, tq_l, tq_r, sp)
    if kind == T_HELLO:
        _need(body, _HELLO.size, "HELLO")
        _, seq, version = _HELLO.unpack(body)
        return Hello(seq, version)
    if kind == T_HELLO_ACK:
        _need(body, _HELLO_ACK.size, "HELLO_ACK")
        _, seq, echo, version, count, board_id = _HELLO_ACK.unpack(body)
        if not 1 <= count <= MAX_ACTUATORS:
            raise FrameError("bad_value", f"HELLO_ACK actuator count {count} not in 1..3")
        return HelloAck(seq, echo, version, count, board_id)
    if kind == T_ERROR:
        fixed = _ERROR.size
        if len(body) < fixed:
            raise FrameError("malformed", f"ERROR frame is {len(body)} bytes, at least {fixed}")
        _, seq, echo, code, size = _ERROR.unpack_from(body)
        _need(body, fixed + size, "ERROR")
        raw = body[fixed:]
        if code not in ERROR_CODES or size > MAX_DETAIL_BYTES or not raw.isascii():
            raise FrameError("bad_value", f"ERROR frame code {code} or detail invalid")
        return ErrorFrame(seq, echo, code, raw.decode("ascii"))
    raise FrameError("unknown_type", f"unknown frame type {kind:#04x}")


def decode_frame(encoded: bytes) -> Frame:
    """One frame from its COBS bytes (without the 0x00); raises :class:`FrameError`."""
    if len(encoded) > MAX_ENCODED_BYTES:
        raise FrameError("oversize", f"frame of {len(encoded)} bytes > {MAX_ENCODED_BYTES}")
    return _decode_body(unseal(encoded, _HEAD.size))


class FrameDecoder:
    """Streaming decoder: ``feed(bytes) -> list[Frame]``; never raises, memory bounded.

    Bytes are buffered up to the next 0x00; a run longer than :data:`MAX_ENCODED_BYTES` is
    dropped (counted once as ``oversize``) and everything up to the next delimiter ignored.
    Rejected frames are counted in ``crc_errors``, ``malformed``, ``bad_value``,
    ``unknown_type`` and ``oversize``; ``last_reason`` says why the latest one was.
    """

    COUNTERS = ("frames_ok", "crc_errors", "malformed", "bad_value", "unknown_type", "oversize")

    def __init__(self) -> None:
        self._buf = bytearray()
        self._discarding = False
        self.frames_ok = 0
        self.crc_errors = 0
        self.malformed = 0
        self.bad_value = 0
        self.unknown_type = 0
        self.oversize = 0
        self.last_reason = ""

    @property
    def rejected(self) -> int:
        """All frames rejected so far, whatever the reason."""
        return self.crc_errors + self.malformed + self.bad_value + self.unknown_type + self.oversize

    @property
    def buffered_bytes(self) -> int:
        return len(self._buf)

    def counters(self) -> dict[str, int]:
        return {name: getattr(self, name) for name in self.COUNTERS}

    def feed(self, data: bytes) -> list[Frame]:
        frames: list[Frame] = []
        buf = self._buf
        start = 0
        end = data.find(0, start)
        while end >= 0:
            if self._discarding:
                self._discarding = False
            elif buf:
                buf += data[start:end]
                self._one(bytes(buf), frames)
                buf.clear()
            elif end > start:
                self._one(data[start:end], frames)
            start = end + 1
            end = data.find(0, start)
        if not self._discarding and start < len(data):
            buf += data[start:]
            if len(buf) > MAX_ENCODED_BYTES:
                self._reject("oversize", f"run of {len(buf)} bytes without a delimiter")
                buf.clear()
                self._discarding = True
        return frames

    def _one(self, encoded: bytes, frames: list[Frame]) -> None:
        try:
            frames.append(decode_frame(encoded))
        except FrameError as exc:
            self._reject(exc.kind, str(exc))
        else:
            self.frames_ok += 1

    def _reject(self, kind: str, reason: str) -> None:
        setattr(self, kind, getattr(self, kind) + 1)
        self.last_reason = reason


__all__ = [
    "BOARD_FAULTS",
    "EN_ACTUATORS",
    "EN_MOTORS",
    "ERROR_CODES",
    "FAULT_WATCHDOG",
    "MAX_ACTUATORS",
    "MAX_BODY_BYTES",
    "MAX_DETAIL_BYTES",
    "MAX_ENCODED_BYTES",
    "MAX_JUMP",
    "MAX_POSITION_M",
    "MAX_TORQUE_NM",
    "PROTOCOL_VERSION",
    "RESYNC_RUN",
    "SEQ_DUPLICATE",
    "SEQ_FAR",
    "SEQ_GAP",
    "SEQ_MODULUS",
    "SEQ_OK",
    "SEQ_OLD",
    "SEQ_RESYNC",
    "ST_ESTOP",
    "ST_MOTORS_ON",
    "T_COMMAND",
    "T_ERROR",
    "T_HELLO",
    "T_HELLO_ACK",
    "T_STATE",
    "Command",
    "ErrorFrame",
    "Frame",
    "FrameDecoder",
    "FrameError",
    "Hello",
    "HelloAck",
    "SequenceTracker",
    "State",
    "decode_frame",
    "encode_command",
    "encode_error",
    "encode_hello",
    "encode_hello_ack",
    "encode_state",
]
