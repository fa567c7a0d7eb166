"""Telemetry chunks as bytes: runs of consecutive 1 kHz samples packed for the database.

A chunk is an ``n × 23`` array of rows ``(seq, *TELEMETRY_FIELDS)`` whose ``seq`` runs
without a gap (:func:`split_contiguous` cuts a drained batch at its gaps). Version 1 of the
blob is a little-endian header ``<BBIq`` — format version, field count (22), sample count
``n``, seq of the first sample — then one zlib stream of, in this order:

- ``t_s``: float64, **bit-exact**: the first value's 64-bit pattern, then the differences
  of successive patterns (a steady tick clock makes them all but constant);
- the 19 physical fields: **float32** (relative precision 2⁻²⁴ ≈ 6·10⁻⁸ — 6 µm at 100 m,
  60 nm/s at 1 m/s; NaN and ±inf kept, magnitudes beyond 3.4·10³⁸ become ±inf), column by
  column, each as the zigzag-coded differences of successive 32-bit patterns (a smooth
  signal differs little from one tick to the next);
- ``state`` and ``fault``: int8, exact (codes outside −128…127 are refused).

Every multi-byte plane is byte-shuffled (all first bytes, then all second bytes, …): the
slowly changing high bytes then form long runs that zlib compresses well. On simulated
sessions this is ~34 bytes a sample against 184 as float64 rows. Decoding returns float64.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from engine.codes import TELEMETRY_FIELDS

FloatArray = NDArray[np.float64]
InflateMap = Callable[
    [Callable[[bytes], tuple[int, int, bytes]], Iterable[bytes]], Iterator[tuple[int, int, bytes]]
]

FORMAT_VERSION = 1
COLUMNS: tuple[str, ...] = ("seq", *TELEMETRY_FIELDS)
"""The columns of an encoded or decoded chunk, in order."""
N_COLUMNS = len(COLUMNS)
T_COLUMN = COLUMNS.index("t_s")
CODE_COLUMNS: tuple[int, ...] = (COLUMNS.index("state"), COLUMNS.index("fault"))
PHYSICAL_COLUMNS: tuple[int, ...] = tuple(
    i for i in range(N_COLUMNS) if i not in (0, T_COLUMN, *CODE_COLUMNS)
)
MAX_SAMPLES = 10_000_000
"""A larger count in a header is taken as corruption (it would need gigabytes to decode)."""
ZLIB_LEVEL = 6

_HEADER = struct.Struct("<BBIq")


def _runs(columns: tuple[int, ...]) -> tuple[tuple[int, int, int], ...]:
    """(first, end, offset in ``columns``) of each run of consecutive column numbers."""
    out: list[tuple[int, int, int]] = []
    for i, c in enumerate(columns):
        if out and out[-1][1] == c:
            out[-1] = (out[-1][0], c + 1, out[-1][2])
        else:
            out.append((c, c + 1, i))
    return tuple(out)


_PHYSICAL_RUNS = _runs(PHYSICAL_COLUMNS)
_BYTES_PER_SAMPLE = 8 + 4 * len(PHYSICAL_COLUMNS) + len(CODE_COLUMNS)


def _shuffle(plane: NDArray[np.generic]) -> bytes:
    """Byte planes of a 2-D array, column-major: column 0's first bytes, its second, …"""
    n, k = plane.shape
    raw = np.ascontiguousarray(plane).view(np.uint8).reshape(n, k, plane.itemsize)
    return raw.transpose(1, 2, 0).tobytes()


def split_contiguous(rows: FloatArray) -> list[FloatArray]:
    """Cut rows ``(seq, *fields)`` wherever ``seq`` does not step by exactly one."""
    if len(rows) == 0:
        return []
    breaks = np.flatnonzero(np.diff(rows[:, 0]) != 1.0) + 1
    return [part for part in np.split(rows, breaks) if len(part)]


def encode_chunk(rows: FloatArray) -> bytes:
    """Pack ``n ≥ 1`` rows ``(seq, *TELEMETRY_FIELDS)`` with consecutive ``seq``.

    Raises ``ValueError`` on a wrong shape, a gap in ``seq`` or a state/fault code that is
    not an integer in −128…127.
    """
    rows = np.asarray(rows, dtype=np.float64)
    if rows.ndim != 2 or rows.shape[1] != N_COLUMNS:
        raise ValueError(f"telemetry chunk must be n × {N_COLUMNS}, got shape {rows.shape}")
    n = len(rows)
    if not 1 <= n <= MAX_SAMPLES:
        raise ValueError(f"telemetry chunk must hold 1 to {MAX_SAMPLES} samples, got {n}")
    seq_first = rows[0, 0]
    if not (np.isfinite(seq_first) and seq_first == int(seq_first)):
        raise ValueError(f"telemetry seq must be an integer, got {seq_first!r}")
    if not np.array_equal(rows[:, 0], seq_first + np.arange(n, dtype=np.float64)):
        raise ValueError("telemetry chunk seq is not contiguous: split it at the gaps first")
    codes = rows[:, CODE_COLUMNS]
    if not np.all((codes == np.round(codes)) & (codes >= -128) & (codes <= 127)):
        raise ValueError("telemetry state/fault codes must be integers in -128…127")

    t_bits = np.ascontiguousarray(rows[:, T_COLUMN]).view(np.uint64)
    t_delta = np.diff(t_bits, prepend=np.uint64(0))  # wraps modulo 2⁶⁴: exact both ways
    with np.errstate(over="ignore"):
        physical = rows[:, PHYSICAL_COLUMNS].astype(np.float32)
    bits = physical.view(np.uint32)
    delta = np.diff(bits, axis=0, prepend=np.zeros((1, bits.shape[1]), np.uint32))
    signed = delta.view(np.int32)
    zigzag = ((signed << 1) ^ (signed >> 31)).view(np.uint32)
    body = b"".join(
        (
            _shuffle(t_delta.reshape(n, 1)),
            _shuffle(zigzag),
            np.ascontiguousarray(codes.T).astype(np.int8).tobytes(),
        )
    )
    header = _HEADER.pack(FORMAT_VERSION, len(TELEMETRY_FIELDS), n, int(seq_first))
    return header + zlib.compress(body, ZLIB_LEVEL)


def _inflate(blob: bytes) -> tuple[int, int, bytes]:
    """Check a blob's header and inflate its body: ``(n, seq_first, body)``."""
    if len(blob) < _HEADER.size:
        raise ValueError(f"telemetry blob too short: {len(blob)} bytes")
    version, fields, n, seq_first = _HEADER.unpack_from(blob, 0)
    if version != FORMAT_VERSION:
        raise ValueError(
            f"telemetry blob format {version} is not supported (only {FORMAT_VERSION})"
        )
    if fields != len(TELEMETRY_FIELDS):
        raise ValueError(f"telemetry blob has {fields} fields, expected {len(TELEMETRY_FIELDS)}")
    if not 1 <= n <= MAX_SAMPLES:
        raise ValueError(f"telemetry blob claims {n} samples (allowed 1 to {MAX_SAMPLES})")
    expected = n * _BYTES_PER_SAMPLE
    inflater = zlib.decompressobj()
    try:
        body = inflater.decompress(memoryview(blob)[_HEADER.size :], expected + 1)
    except zlib.error as exc:
        raise ValueError(f"telemetry blob is corrupt: {exc}") from None
    complete = inflater.eof and not inflater.unconsumed_tail and not inflater.unused_data
    if len(body) != expected or not complete:
        raise ValueError(f"telemetry blob body does not hold {n} samples")
    return n, seq_first, body


@dataclass(frozen=True)
class DecodedColumns:
    """Decoded chunks as stored, without widening: ``seq`` (int64), ``t_s`` (float64,
    engine clock), ``physical`` (float32, ``N × 19`` in ``PHYSICAL_COLUMNS`` order) and
    ``codes`` (int8, ``N × 2``: state, fault). For readers that reduce the data at once."""

    seq: NDArray[np.int64]
    t_s: FloatArray
    physical: NDArray[np.float32]
    codes: NDArray[np.int8]

    def __len__(self) -> int:
        return len(self.seq)

    def rows(self) -> FloatArray:
        """The ``N × 23`` float64 rows ``(seq, *TELEMETRY_FIELDS)``."""
        out = np.empty((len(self.seq), N_COLUMNS), dtype=np.float64)
        out[:, 0] = self.seq
        out[:, T_COLUMN] = self.t_s
        for lo, hi, src in _PHYSICAL_RUNS:  # contiguous column runs: no fancy-index scatter
            out[:, lo:hi] = self.physical[:, src : src + hi - lo]
        out[:, CODE_COLUMNS] = self.codes
        return out


def _decode_bodies(n: int, seq_firsts: list[int], bodies: list[bytes]) -> DecodedColumns:
    """``g`` inflated bodies of ``n`` samples each, decoded together, chunk after chunk."""
    g = len(bodies)
    k = len(PHYSICAL_COLUMNS)
    raw = np.frombuffer(b"".join(bodies), dtype=np.uint8).reshape(g, n * _BYTES_PER_SAMPLE)
    t_end = 8 * n
    p_end = t_end + 4 * k * n
    t_planes = raw[:, :t_end].reshape(g, 8, n).transpose(0, 2, 1)
    t_delta = np.ascontiguousarray(t_planes).view(np.uint64).reshape(g, n)
    t_bits = np.cumsum(t_delta, axis=1, dtype=np.uint64)
    p_planes = raw[:, t_end:p_end].reshape(g, k, 4, n).transpose(0, 3, 1, 2)
    zigzag = p_planes.copy().view(np.uint32).reshape(g, n, k)  # our own: modified in place
    # Zigzag back to two's complement, (z >> 1) ^ -(z & 1), in uint32 (0 - 1 wraps to all
    # ones) and in place: fresh large temporaries cost more in page faults than the arithmetic.
    delta = zigzag & np.uint32(1)
    np.subtract(np.uint32(0), delta, out=delta)
    zigzag >>= np.uint32(1)
    delta ^= zigzag
    bits = np.cumsum(delta, axis=1, dtype=np.uint32, out=delta)
    codes = raw[:, p_end:].view(np.int8).reshape(g, len(CODE_COLUMNS), n)
    seq = np.asarray(seq_firsts, dtype=np.int64)[:, None] + np.arange(n, dtype=np.int64)
    return DecodedColumns(
        seq=seq.reshape(g * n),
        t_s=t_bits.view(np.float64).reshape(g * n),
        physical=bits.view(np.float32).reshape(g * n, k),
        codes=np.ascontiguousarray(codes.transpose(0, 2, 1)).reshape(g * n, len(CODE_COLUMNS)),
    )


def decode_columns(blobs: Sequence[bytes], inflate: InflateMap | None = None) -> DecodedColumns:
    """Decode many blobs of :func:`encode_chunk`, samples in the order given, as stored
    (:class:`DecodedColumns`). Bodies of the same length are decoded together (the
    per-chunk numpy overhead is most of a small chunk's cost); ``inflate`` maps the
    inflation over the blobs (e.g. a thread pool's ``map``: zlib releases the GIL).

    Raises ``ValueError`` naming what is wrong for a blob that is not a version-1 chunk.
    """
    inflated = list((inflate or map)(_inflate, blobs))
    by_n: dict[int, list[int]] = {}
    for i, (n, _, _) in enumerate(inflated):
        by_n.setdefault(n, []).append(i)
    if len(by_n) == 1:  # the common case: every chunk the same length, already in order
        ((n, _),) = by_n.items()
        return _decode_bodies(n, [f for _, f, _ in inflated], [b for _, _, b in inflated])
    parts: dict[int, DecodedColumns] = {}
    for n, members in by_n.items():
        group = _decode_bodies(
            n, [inflated[i][1] for i in members], [inflated[i][2] for i in members]
        )
        for j, i in enumerate(members):
            sl = slice(j * n, (j + 1) * n)
            parts[i] = DecodedColumns(
                group.seq[sl], group.t_s[sl], group.physical[sl], group.codes[sl]
            )
    ordered = [parts[i] for i in range(len(inflated))]
    if not ordered:
        k = len(PHYSICAL_COLUMNS)
        return DecodedColumns(
            np.empty(0, np.int64),
            np.empty(0),
            np.empty((0, k), np.float32),
            np.empty((0, len(CODE_COLUMNS)), np.int8),
        )
    return DecodedColumns(
        np.concatenate([p.seq for p in ordered]),
        np.concatenate([p.t_s for p in ordered]),
        np.concatenate([p.physical for p in ordered]),
        np.concatenate([p.codes for p in ordered]),
    )


def decode_chunks(blobs: Sequence[bytes], inflate: InflateMap | None = None) -> FloatArray:
    """Decode many blobs into one ``N × 23`` float64 array ``(seq, *TELEMETRY_FIELDS)``,
    rows in the order given (see :func:`decode_columns`)."""
    return decode_columns(blobs, inflate).rows()


def decode_chunk(blob: bytes) -> FloatArray:
    """Unpack a blob of :func:`encode_chunk` into an ``n × 23`` float64 array.

    Raises ``ValueError`` naming what is wrong for a blob that is not a version-1 chunk.
    """
    return decode_chunks([blob])
