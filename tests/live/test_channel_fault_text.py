"""The latched fault's detail in the shared block: whole or not at all, cut at a
character boundary."""

from __future__ import annotations

from engine.live.channel import _HEAD, FAULT_TEXT_BYTES, OFF_FAULT_TEXT, Channel


def test_fault_text_round_trip_and_cut() -> None:
    ch = Channel.create(slots=16)
    try:
        assert ch.fault_text() == (0, "")  # none latched yet
        ch.write_fault_text(1, "calibration_failed: left side mass 0.1 kg outside 0.3–50 kg")
        assert ch.fault_text() == (1, "calibration_failed: left side mass 0.1 kg outside 0.3–50 kg")
        long = "é" * 200  # 400 bytes of UTF-8: 120 whole characters fit in 240 bytes
        ch.write_fault_text(2, long)
        number, text = ch.fault_text()
        assert number == 2 and text == "é" * (FAULT_TEXT_BYTES // 2)
        ch.write_fault_text(3, "x" * 239 + "é")  # the 2-byte é would straddle the end
        assert ch.fault_text() == (3, "x" * 239)
        ch.write_fault_text(4, "short")  # no tail of the longer text before it
        assert ch.fault_text() == (4, "short")
    finally:
        ch.close()


def test_a_text_being_written_is_never_read_as_whole() -> None:
    ch = Channel.create(slots=16)
    try:
        ch.write_fault_text(1, "encoder_jump: encoder steps 20000/0 counts")
        _HEAD.pack_into(ch.buf, OFF_FAULT_TEXT, -1)  # the engine stopped mid-write
        assert ch.fault_text() == (-1, "")
    finally:
        ch.close()
