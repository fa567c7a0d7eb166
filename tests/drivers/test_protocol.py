"""The wire protocol as pure code: round trips, split/joined buffers, corruption, garbage.

Hand-checkable anchors: CRC-16/CCITT-FALSE of b"123456789" is 0x29B1; COBS of
b"\\x11\\x22\\x00\\x33" is b"\\x03\\x11\\x22\\x02\\x33"; a STATE with 2 actuators has a
38 + 2·4 = 46-byte body + 2 CRC bytes, so 48 raw bytes stuff into 49 (one code byte in
front: frames are under 254 bytes) and go out as 50 with the delimiter.
"""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.serial.framing import cobs_decode, cobs_encode, crc16
from drivers.serial.protocol import (
    ERR_BAD_VERSION,
    MAX_ENCODED_BYTES,
    ST_ESTOP,
    Command,
    ErrorFrame,
    FrameDecoder,
    FrameError,
    Hello,
    HelloAck,
    SequenceTracker,
    State,
    decode_frame,
    encode_command,
    encode_error,
    encode_hello,
    encode_hello_ack,
    encode_state,
)


def f32(x: float) -> float:
    return float(struct.unpack("<f", struct.pack("<f", x))[0])


STATE = State(7, 3, 123_456, -42, 1_000_000, f32(1.5), f32(-2.25), 0b0110, 0b01, ST_ESTOP, 0,
              (f32(0.01), f32(0.076)))  # fmt: skip
ALL_FRAMES = [
    encode_hello(1),
    encode_hello_ack(1, 1, 2, 0xABCD),
    encode_command(2, 1.0, -1.0, (0.1, 0.05)),
    encode_state(STATE),
    encode_error(9, 3, ERR_BAD_VERSION, "board speaks v1"),
]


def test_hand_checked_anchors() -> None:
    assert crc16(b"123456789") == 0x29B1
    assert cobs_encode(b"\x11\x22\x00\x33") == b"\x03\x11\x22\x02\x33"
    assert cobs_decode(b"\x03\x11\x22\x02\x33") == b"\x11\x22\x00\x33"
    assert len(encode_state(STATE)) == 51  # 0x00, 49 stuffed bytes, 0x00
    assert len(encode_command(1, 0.0, 0.0, (0.0, 0.0))) == 19 + 8 + 2 + 3


def test_round_trip_of_every_frame_type() -> None:
    frames = FrameDecoder().feed(b"".join(ALL_FRAMES))
    assert frames == [
        Hello(1, 1),
        HelloAck(1, 1, 1, 2, 0xABCD),
        Command(2, 0, 3, 1.0, -1.0, (f32(0.1), f32(0.05))),
        STATE,
        ErrorFrame(9, 3, ERR_BAD_VERSION, "board speaks v1"),
    ]


@given(
    seq=st.integers(0, 2**32 - 1),
    torques=st.tuples(*[st.floats(-1000, 1000, width=32)] * 2),
    setpoints=st.lists(st.floats(-1, 1, width=32), max_size=3),
    enable=st.integers(0, 3),
    beat=st.integers(0, 2**32 - 1),
)
def test_command_round_trip(
    seq: int, torques: tuple[float, float], setpoints: list[float], enable: int, beat: int
) -> None:
    raw = encode_command(seq, *torques, tuple(setpoints), enable, beat)
    want = Command(seq, beat, enable, *torques, tuple(setpoints))
    assert decode_frame(raw.strip(b"\x00")) == want


@given(
    counts=st.tuples(*[st.integers(-(2**31), 2**31 - 1)] * 2),
    n=st.integers(1, 3),
    t_us=st.integers(0, 2**64 - 1),
    pos=st.floats(-1, 1, width=32),
)
def test_state_round_trip(counts: tuple[int, int], n: int, t_us: int, pos: float) -> None:
    state = STATE._replace(
        encoder_left_counts=counts[0],
        encoder_right_counts=counts[1],
        board_time_us=t_us,
        positions_m=(pos,) * n,
        limit_flags=0,
        zero_flags=0,
    )
    assert FrameDecoder().feed(encode_state(state)) == [state]


def test_split_at_every_byte_boundary() -> None:
    stream = b"".join(ALL_FRAMES)
    expected = FrameDecoder().feed(stream)
    for cut in range(len(stream) + 1):
        dec = FrameDecoder()
        assert dec.feed(stream[:cut]) + dec.feed(stream[cut:]) == expected
    dec = FrameDecoder()
    assert [f for b in stream for f in dec.feed(bytes([b]))] == expected
    assert dec.rejected == 0


def test_many_frames_in_one_buffer() -> None:
    states = [STATE._replace(seq=i) for i in range(200)]
    dec = FrameDecoder()
    assert dec.feed(b"".join(encode_state(s) for s in states)) == states
    assert dec.frames_ok == 200


def test_a_cut_frame_costs_only_itself() -> None:
    """Every frame starts with a delimiter too: a frame cut short (its tail and closing
    0x00 lost) is ended by the next frame's leading 0x00, so that next frame is decoded.
    With one delimiter per frame the next frame was read as the cut one's tail and lost
    with it (the emulator's truncate then cost two STATEs, and runs of five stopped a
    session)."""
    good = encode_state(STATE)
    for cut in range(2, len(good) - 1):  # at least one byte of its own, its 0x00 lost
        dec = FrameDecoder()
        assert dec.feed(good[:cut] + good + good) == [STATE, STATE]
        assert dec.rejected == 1
    # A sender of the older form (no leading 0x00) is still understood.
    assert FrameDecoder().feed(good[1:] + good[1:]) == [STATE, STATE]


def test_every_single_bit_flip_is_rejected_and_the_next_frame_decodes() -> None:
    good = encode_state(STATE)
    for frame in ALL_FRAMES:
        for bit in range(8 * (len(frame) - 1)):  # all but the delimiter
            bad = bytearray(frame)
            bad[bit // 8] ^= 1 << (bit % 8)
            dec = FrameDecoder()
            frames = dec.feed(bytes(bad) + good)
            # A flip may create a delimiter (two rejected pieces) but never a false frame.
            assert frames == [STATE], (frame, bit)
            assert dec.rejected >= 1


def test_replayed_frames_are_flagged_by_the_tracker() -> None:
    t = SequenceTracker()
    assert [t.check(s) for s in (10, 11, 11, 14, 12, 15)] == [
        "ok", "ok", "duplicate", "gap", "old", "ok"
    ]  # fmt: skip
    assert (t.duplicates, t.old, t.gaps, t.dropped) == (1, 1, 1, 2)
    t = SequenceTracker()
    assert [t.check(s) for s in (2**32 - 1, 0, 1)] == ["ok", "ok", "ok"]  # wraps


def test_non_finite_floats_are_rejected_on_encode_and_decode() -> None:
    for bad in (math.nan, math.inf, -math.inf, 1e6):
        with pytest.raises(ValueError):
            encode_command(1, bad, 0.0)
        with pytest.raises(ValueError):
            encode_command(1, 0.0, 0.0, (0.1, bad))
    # Forge a STATE with a NaN torque and a valid CRC: the decoder still refuses it.
    from drivers.serial.framing import seal

    body = bytearray(cobs_decode(encode_state(STATE).strip(b"\x00"))[:-2])
    struct.pack_into("<f", body, 25, math.nan)
    dec = FrameDecoder()
    assert dec.feed(seal(bytes(body))) == []
    assert dec.bad_value == 1 and "not finite" in dec.last_reason


def test_bad_lengths_types_and_flags_are_rejected_with_a_reason() -> None:
    from drivers.serial.framing import seal

    body = cobs_decode(encode_state(STATE).strip(b"\x00"))[:-2]
    cases = {
        body[:-1]: "malformed",  # one byte short
        body + b"\x00": "malformed",  # one byte long
        b"\x55" + body[1:]: "unknown_type",
        body[:-9] + b"\x04" + body[-8:]: "bad_value",  # 4 actuators
    }
    for raw, kind in cases.items():
        with pytest.raises(FrameError) as err:
            decode_frame(seal(raw).strip(b"\x00"))
        assert err.value.kind == kind, raw
    wrong_flags = STATE._replace(zero_flags=0b100)  # actuator 2 of 2
    with pytest.raises(FrameError, match="flag"):
        decode_frame(encode_state(wrong_flags).strip(b"\x00"))


def test_buffer_stays_bounded_on_a_stream_without_delimiters() -> None:
    dec = FrameDecoder()
    for _ in range(1000):
        assert dec.feed(b"\x01\x02\x03" * 50) == []
        assert dec.buffered_bytes <= MAX_ENCODED_BYTES
    assert dec.oversize == 1  # one run, counted once
    assert dec.feed(b"\x00" + encode_state(STATE)) == [STATE]


@settings(max_examples=300)
@given(st.binary(max_size=600), st.integers(0, 600))
def test_random_garbage_never_raises(garbage: bytes, cut: int) -> None:
    dec = FrameDecoder()
    dec.feed(garbage[:cut])
    dec.feed(garbage[cut:])
    assert dec.buffered_bytes <= MAX_ENCODED_BYTES
    # After a delimiter the decoder is back in sync.
    assert dec.feed(b"\x00" + encode_state(STATE))[-1] == STATE


@given(st.binary(max_size=300))
def test_cobs_round_trip(data: bytes) -> None:
    enc = cobs_encode(data)
    assert 0 not in enc
    assert cobs_decode(enc) == data


def test_a_far_jump_is_not_adopted_and_a_restarted_peer_is_resynced() -> None:
    from drivers.serial.protocol import MAX_JUMP, RESYNC_RUN

    t = SequenceTracker()
    forged = 100 + 2**30  # a valid CRC, a number 2³⁰ ahead
    assert [t.check(s) for s in (100, forged, 101, 102)] == ["ok", "far", "ok", "ok"]
    assert t.check(102 + MAX_JUMP) == "gap"  # the largest gap still adopted
    assert (t.far, t.last) == (1, 102 + MAX_JUMP)
    # A peer that starts over at 1: old, old, … until RESYNC_RUN in a row count on.
    verdicts = [t.check(s) for s in range(1, RESYNC_RUN + 2)]
    assert verdicts == ["old"] * (RESYNC_RUN - 1) + ["resync", "ok"]
    assert (t.resyncs, t.last) == (1, RESYNC_RUN + 1)
    # Scattered replays never add up to a resync: each good frame breaks the run.
    t = SequenceTracker()
    seen = []
    for s in range(1000, 1100):
        seen += [t.check(s), t.check(s - 500)]
    assert seen.count("resync") == 0 and t.last == 1099
