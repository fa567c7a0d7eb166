"""Byte stuffing and integrity of one frame: COBS with a 0x00 delimiter, and CRC-16.

A frame on the wire is ``0x00 COBS(body + CRC16 little-endian) 0x00``. COBS leaves no 0x00
inside a frame, so a receiver resynchronises at the next delimiter after any loss; the CRC
is CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, ``binascii.crc_hqx``), which detects every
1-, 2- and 3-bit error and every burst up to 16 bits in frames this short. Pure code.
"""

from __future__ import annotations

import binascii
import struct

_CRC = struct.Struct("<H")
CRC_BYTES = _CRC.size


class FrameError(ValueError):
    """A frame failed a check; ``kind`` names the decoder counter it belongs to."""

    def __init__(self, kind: str, reason: str) -> None:
        super().__init__(reason)
        self.kind = kind


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE of ``data`` (check value of b"123456789" is 0x29B1)."""
    return binascii.crc_hqx(data, 0xFFFF)


def cobs_encode(data: bytes) -> bytes:
    """Consistent-overhead byte stuffing: the result has no 0x00 byte."""
    out = bytearray()
    for block in data.split(b"\x00"):
        while len(block) >= 254:
            out.append(255)
            out += block[:254]
            block = block[254:]
        out.append(len(block) + 1)
        out += block
    return bytes(out)


def _cobs_decode_general(data: bytes) -> bytes:
    out = bytearray()
    i, n = 0, len(data)
    while i < n:
        code = data[i]
        if code == 0:
            raise FrameError("malformed", "zero byte inside a COBS run")
        j = i + code
        if j > n:
            raise FrameError("malformed", "COBS run ends early (truncated frame)")
        out += data[i + 1 : j]
        i = j
        if code < 255 and i < n:
            out.append(0)
    return bytes(out)


def cobs_decode(data: bytes) -> bytes:
    """Inverse of :func:`cobs_encode`; raises :class:`FrameError` on a broken run.

    Frames here are shorter than 254 bytes, so each code byte but the first simply becomes
    a 0x00 of the output: overwrite them in place instead of slicing block by block.
    """
    n = len(data)
    out = bytearray(data)
    i = 0
    while i < n:
        code = data[i]
        if code == 0:
            raise FrameError("malformed", "zero byte inside a COBS run")
        j = i + code
        if j >= n:
            if j > n:
                raise FrameError("malformed", "COBS run ends early (truncated frame)")
            break
        if code == 255:
            return _cobs_decode_general(data)
        out[j] = 0
        i = j
    del out[0]
    return bytes(out)


def seal(body: bytes) -> bytes:
    """Append the CRC, stuff, delimit on both sides: the bytes to write.

    The leading 0x00 ends whatever came before: a frame cut short loses its own
    delimiter, and without this one the next, intact frame was read as its tail and
    lost with it (at 5 % of STATEs cut, runs of five stale ticks came every few seconds
    and rightly stopped the session). An empty frame between two is ignored."""
    return b"\x00" + cobs_encode(body + _CRC.pack(crc16(body))) + b"\x00"


def unseal(encoded: bytes, min_body: int) -> bytes:
    """The body of one stuffed frame (no delimiter), checked; raises :class:`FrameError`."""
    raw = cobs_decode(encoded)
    if len(raw) < min_body + CRC_BYTES:
        raise FrameError("malformed", f"frame of {len(raw)} bytes is too short")
    body = raw[:-CRC_BYTES]
    if crc16(body) != _CRC.unpack_from(raw, len(body))[0]:
        raise FrameError("crc_errors", "CRC mismatch")
    return body
