"""A recorded session's telemetry, read back for analysis at the report rate.

The loop records at 1 kHz; reports analyse at ``REPORT_RATE_HZ`` = 200 Hz (SmartWheel's
export rate; the push filters cut at 15 and 6 Hz, far below its 100 Hz Nyquist). Samples are
grouped in blocks of ``loop rate / 200`` by their ``seq`` (block ``(seq − first seq) //
factor``), and each block becomes one sample: the mean of each physical field (a boxcar
that also averages encoder quantisation) at the block's mean time; a block counts as
running only if every sample in it was running, and carries the worst fault code in it; a
block that lost samples to a gap averages those it has. The loop's rate is read off the
recorded clock (the median step). Pages of chunks are read, decoded and summed on
``DECODE_THREADS`` threads side by side (zlib and numpy's large-array loops release the
GIL), so an hour never sits in memory at full rate (≈ 90 MB reduced against ≈ 660 MB).
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from sqlalchemy import Select, select
from sqlalchemy.orm import Session

from app.db.models import TelemetryChunk, TrainingSession
from app.telemetry_codec import COLUMNS, PHYSICAL_COLUMNS, DecodedColumns, decode_columns
from engine.codes import TELEMETRY_FIELDS

F64 = NDArray[np.float64]
REPORT_RATE_HZ = 200.0
PAGE_CHUNKS = 256
RUNNING = 3.0
NOT_ANALYSED = ("hand_left_nm", "hand_right_nm", "state", "fault", "lateness_us", "exec_us")
"""Telemetry fields a report does not reduce (the sim rider's own hand torques, the codes,
which are reduced apart, and the loop's timing)."""
PHYSICAL: tuple[str, ...] = tuple(f for f in TELEMETRY_FIELDS if f not in NOT_ANALYSED)
"""The fields reduced to block means, ``t_s`` first (the channel's order)."""


@dataclass(frozen=True)
class ReducedTelemetry:
    """Block means at ``rate_hz``: ``columns`` holds :data:`PHYSICAL` (float64) plus
    ``running`` (0/1) and ``fault`` (the worst code in the block); ``source_rate_hz`` is the
    loop's rate and ``source_samples`` how many samples were read."""

    rate_hz: float
    source_rate_hz: float
    source_samples: int
    columns: dict[str, F64]

    def __len__(self) -> int:
        return len(self.columns["t_s"])


_PHYS_NAMES = tuple(COLUMNS[i] for i in PHYSICAL_COLUMNS)
_KEEP = [_PHYS_NAMES.index(name) for name in PHYSICAL if name != "t_s"]
"""Where each of PHYSICAL's fields but ``t_s`` sits in the decoded float32 block."""
_STATE, _FAULT = 0, 1  # columns of DecodedColumns.codes
DECODE_THREADS = 2


@dataclass(frozen=True)
class _BlockSums:
    """Per block: its id, the sums of the physical fields (field-major, ``k × blocks``: each
    field's row becomes its column without a copy), the sample count, the running sample
    count and the worst fault code; blocks in ascending id order."""

    ids: F64
    sums: F64
    count: F64
    running: F64
    fault: F64

    @staticmethod
    def of(cols: DecodedColumns, seq0: int, factor: int) -> _BlockSums:
        ids = ((cols.seq - seq0) // factor).astype(np.float64)
        starts = _group_starts(ids)
        sums = np.empty((len(PHYSICAL), len(starts)))
        sums[0] = np.add.reduceat(cols.t_s, starts)
        # float32 as stored, summed in float64: no widened copy of the whole page first.
        sums[1:] = np.add.reduceat(cols.physical[:, _KEEP], starts, axis=0, dtype=np.float64).T
        state = cols.codes[:, _STATE]
        return _BlockSums(
            ids[starts],
            sums,
            np.diff(np.append(starts, len(ids))).astype(np.float64),
            np.add.reduceat((state == RUNNING).astype(np.float64), starts),
            np.maximum.reduceat(cols.codes[:, _FAULT], starts).astype(np.float64),
        )

    @staticmethod
    def group(ids: F64, sums: F64, count: F64, running: F64, fault: F64) -> _BlockSums:
        starts = _group_starts(ids)
        return _BlockSums(
            ids[starts],
            np.add.reduceat(sums, starts, axis=1),
            np.add.reduceat(count, starts),
            np.add.reduceat(running, starts),
            np.maximum.reduceat(fault, starts),
        )

    @staticmethod
    def merge(parts: list[_BlockSums]) -> _BlockSums:
        """Join pages in order; a block split across two pages is summed back together
        (only there can an id repeat, so the common case is a plain concatenation)."""
        joined = [np.concatenate([getattr(p, f) for p in parts], axis=-1) for f in _BLOCK_FIELDS]
        if not np.any(np.diff(joined[0]) == 0):
            return _BlockSums(*joined)
        return _BlockSums.group(*joined)


_BLOCK_FIELDS = ("ids", "sums", "count", "running", "fault")


def _group_starts(ids: F64) -> NDArray[np.intp]:
    return np.flatnonzero(np.concatenate(([True], np.diff(ids) != 0)))


def _rate_of(cols: DecodedColumns) -> float:
    steps = np.diff(cols.t_s)
    steps = steps[steps > 0]
    if not len(steps):
        return 1000.0  # one sample: the loop's default rate
    return float(round(1.0 / float(np.median(steps))))


def _page_query(session_id: int, first: int, last: int) -> Select[bytes]:
    return (
        select(TelemetryChunk.data)
        .where(TelemetryChunk.session_id == session_id)
        .where(TelemetryChunk.seq_first >= first, TelemetryChunk.seq_first <= last)
        .order_by(TelemetryChunk.seq_first)
    )


def load_reduced(
    session_factory: Callable[[], Session],
    session_id: int,
    rate_hz: float = REPORT_RATE_HZ,
) -> ReducedTelemetry:
    """The session's whole telemetry reduced to ``rate_hz`` (see the module docstring);
    times session-relative [s].

    Raises ``LookupError`` for an unknown session, ``ValueError`` from the codec for a
    corrupt chunk.
    """
    names = (*PHYSICAL, "running", "fault")
    with session_factory() as db:
        row = db.get(TrainingSession, session_id)
        if row is None:
            raise LookupError(f"no session {session_id}")
        t0 = row.engine_t0_s
        firsts = db.scalars(
            select(TelemetryChunk.seq_first)
            .where(TelemetryChunk.session_id == session_id)
            .order_by(TelemetryChunk.seq_first)
        ).all()
        head = db.scalar(_page_query(session_id, firsts[0], firsts[0])) if firsts else None
    if t0 is None or head is None:
        empty = {name: np.empty(0) for name in names}
        return ReducedTelemetry(rate_hz, 1000.0, 0, empty)
    first = decode_columns([head])
    source_rate_hz = _rate_of(first)
    factor = max(1, round(source_rate_hz / rate_hz))
    seq0 = int(first.seq[0])
    pages = [
        (firsts[i], firsts[min(i + PAGE_CHUNKS, len(firsts)) - 1])
        for i in range(0, len(firsts), PAGE_CHUNKS)
    ]

    def page(bounds: tuple[int, int]) -> tuple[int, _BlockSums]:
        with session_factory() as db:
            blobs = db.scalars(_page_query(session_id, *bounds)).all()
        cols = decode_columns(blobs)
        return len(cols), _BlockSums.of(cols, seq0, factor)

    with ThreadPoolExecutor(DECODE_THREADS, thread_name_prefix="report-decode") as pool:
        done = list(pool.map(page, pages))
    blocks = _BlockSums.merge([b for _, b in done])
    # In place, and each field a row of the one array: fresh large arrays cost more in page
    # faults on this kind of machine (~2 ms a MB) than the arithmetic.
    means = blocks.sums
    means /= blocks.count
    columns = {name: means[i] for i, name in enumerate(PHYSICAL)}
    columns["t_s"] -= t0
    columns["running"] = (blocks.running == blocks.count).astype(np.float64)
    columns["fault"] = blocks.fault
    return ReducedTelemetry(
        source_rate_hz / factor, source_rate_hz, sum(n for n, _ in done), columns
    )
