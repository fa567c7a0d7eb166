"""The chunk codec: exact where promised, float32 elsewhere, and loud about bad blobs."""

from __future__ import annotations

import struct
import zlib

import numpy as np
import pytest

from app.telemetry_codec import (
    COLUMNS,
    FORMAT_VERSION,
    decode_chunk,
    encode_chunk,
    split_contiguous,
)
from tests.app.telemetry_rows import row

COL = {name: i for i, name in enumerate(COLUMNS)}


def rows(seqs: list[int], state: int = 3, fault: int = 0) -> np.ndarray:
    return np.array([row(s, state, fault) for s in seqs])


def test_round_trip_exact_columns_and_float32_fields() -> None:
    data = rows(list(range(1000, 1250)))
    data[:, COL["x_m"]] = 0.1  # not exact in float32: 0.100000001490116…
    data[7, COL["state"]] = -1  # the loop's "unknown state"
    data[9, COL["fault"]] = 18
    out = decode_chunk(encode_chunk(data))
    assert out.dtype == np.float64
    assert out.shape == (250, 23)
    for name in ("seq", "t_s", "state", "fault"):  # bit-exact
        assert np.array_equal(out[:, COL[name]], data[:, COL[name]])
    assert out[0, COL["t_s"]] == 101.0  # 100 s + 1000 ms
    assert out[7, COL["state"]] == -1.0
    assert out[9, COL["fault"]] == 18.0
    assert out[0, COL["x_m"]] == float(np.float32(0.1))
    assert out[0, COL["x_m"]] == pytest.approx(0.1, rel=2**-24)
    # The row helper's fields are k + i/4: exact in float32, so they come back exactly.
    assert out[3, COL["y_m"]] == 1003 + 2 / 4
    assert out[3, COL["exec_us"]] == 1003 + 19 / 4


def test_non_finite_fields_survive() -> None:
    data = rows([0, 1, 2])
    data[0, COL["pitch_rad"]] = np.nan
    data[1, COL["roll_rad"]] = np.inf
    data[2, COL["force_left_n"]] = -1e300  # beyond float32: stored as −inf
    out = decode_chunk(encode_chunk(data))
    assert np.isnan(out[0, COL["pitch_rad"]])
    assert out[1, COL["roll_rad"]] == np.inf
    assert out[2, COL["force_left_n"]] == -np.inf
    assert out[2, COL["t_s"]] == 100.002


def test_one_sample_chunk() -> None:
    out = decode_chunk(encode_chunk(rows([42])))
    assert out[0, 0] == 42 and out[0, 1] == 100.042


def test_smooth_signals_compress_well() -> None:
    n = 1000
    data = rows(list(range(n)))
    k = np.arange(n)
    for name in COLUMNS[2:]:
        if name not in ("state", "fault"):
            data[:, COL[name]] = np.sin(2 * np.pi * k / 800 + COL[name])
    blob = encode_chunk(data)
    assert len(blob) / n < 40  # 184 bytes a sample as float64 rows


def test_split_contiguous_cuts_at_gaps() -> None:
    parts = split_contiguous(rows([0, 1, 2, 5, 6, 9]))
    assert [list(p[:, 0]) for p in parts] == [[0, 1, 2], [5, 6], [9]]
    assert split_contiguous(np.empty((0, 23))) == []


@pytest.mark.parametrize(
    ("bad", "message"),
    [
        (np.zeros((3, 22)), "n × 23"),
        (np.zeros((0, 23)), "1 to"),
        (rows([0, 1, 3]), "not contiguous"),
        (rows([0, 1], state=200), "-128…127"),
    ],
)
def test_encode_refuses(bad: np.ndarray, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        encode_chunk(bad)


def test_encode_refuses_fractional_code() -> None:
    data = rows([0, 1])
    data[1, COL["fault"]] = 1.5
    with pytest.raises(ValueError, match="integers"):
        encode_chunk(data)


def _blob() -> bytes:
    return encode_chunk(rows(list(range(10))))


def _with_header(version: int, fields: int, n: int) -> bytes:
    blob = _blob()
    return struct.pack("<BBIq", version, fields, n, 0) + blob[14:]


@pytest.mark.parametrize(
    ("blob", "message"),
    [
        (b"", "too short"),
        (b"\x01\x16\x00", "too short"),
        (_with_header(FORMAT_VERSION + 1, 22, 10), "format 2 is not supported"),
        (_with_header(FORMAT_VERSION, 21, 10), "21 fields"),
        (_with_header(FORMAT_VERSION, 22, 0), "claims 0 samples"),
        (_with_header(FORMAT_VERSION, 22, 11), "does not hold 11 samples"),
        (_with_header(FORMAT_VERSION, 22, 9), "does not hold 9 samples"),
        (_blob()[:-5], "does not hold 10 samples"),
        (_blob()[:14] + b"not zlib at all", "corrupt"),
        (_blob() + b"trailing", "does not hold 10 samples"),
        (_blob()[:14] + zlib.compress(b"\0" * 10), "does not hold 10 samples"),
    ],
)
def test_malformed_blob_is_a_value_error(blob: bytes, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        decode_chunk(blob)
