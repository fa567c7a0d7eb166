"""Reading a session's recorded telemetry back: by time range, decimated, as CSV or JSON.

Times here are session-relative (seconds since the session's ``engine_t0_s``), rounded to
the nanosecond so that a 1 kHz clock reads ``0.001``, not ``0.0010000000000001563``. A
range is half-open, ``from_s ≤ t_s < to_s``, either end optional; ``every = N`` keeps
samples 0, N, 2N, … of those in the range. Chunks are read page by page, each page in a
short database session of its own, so a long export neither holds one read transaction
open nor builds the whole session in memory: :func:`iter_telemetry` yields pieces of at
most ~``piece_samples`` samples and the writers stream bytes piece by piece. Values come
back as stored (:mod:`app.telemetry_codec`): ``seq``, ``t_s``, ``state``, ``fault`` exact,
the physical fields at float32 precision — which is also how the writers print them
(shortest repr that reads back the same float32).
"""

from __future__ import annotations

import io
import json
import math
import queue
import threading
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.csv as pa_csv
from numpy.typing import NDArray
from sqlalchemy import select
from sqlalchemy.orm import Session

from app.db.models import TelemetryChunk, TrainingSession
from app.telemetry_codec import CODE_COLUMNS, COLUMNS, T_COLUMN, decode_chunks

FloatArray = NDArray[np.float64]

EXPORT_COLUMNS: tuple[str, ...] = COLUMNS
"""Column names, units in the names: ``seq``, ``t_s`` (session-relative), the fields."""
PAGE_CHUNKS = 128
_T_SLACK_S = 1e-6  # the chunk's stored t bounds are unrounded: widen the SQL filter a hair


def _arrow_type(i: int) -> pa.DataType:
    if i == 0:
        return pa.int64()
    if i == T_COLUMN:
        return pa.float64()
    return pa.int8() if i in CODE_COLUMNS else pa.float32()


_ARROW_TYPES: tuple[pa.DataType, ...] = tuple(_arrow_type(i) for i in range(len(COLUMNS)))


@dataclass(frozen=True)
class TelemetryTable:
    """Telemetry as column arrays (float64, all the same length), ``EXPORT_COLUMNS`` order."""

    columns: dict[str, FloatArray]

    def __len__(self) -> int:
        return len(self.columns["seq"])

    @classmethod
    def from_rows(cls, rows: FloatArray) -> TelemetryTable:
        by_column = np.ascontiguousarray(rows.T)  # one copy, then a view a column
        return cls(dict(zip(COLUMNS, by_column, strict=True)))


def _check_query(from_s: float | None, to_s: float | None, every: int) -> None:
    for name, v in (("from_s", from_s), ("to_s", to_s)):
        if v is not None and not math.isfinite(v):
            raise ValueError(f"{name} must be a finite number of seconds, got {v!r}")
    if from_s is not None and to_s is not None and to_s < from_s:
        raise ValueError(f"to_s = {to_s:g} is before from_s = {from_s:g}")
    if isinstance(every, bool) or not isinstance(every, int) or every < 1:
        raise ValueError(f"every must be a whole number ≥ 1, got {every!r}")


def iter_telemetry(
    session_factory: Callable[[], Session],
    session_id: int,
    from_s: float | None = None,
    to_s: float | None = None,
    every: int = 1,
    piece_samples: int = 50_000,
) -> Iterator[TelemetryTable]:
    """A session's telemetry in ``from_s ≤ t_s < to_s``, every ``every``-th sample, in pieces.

    Raises ``LookupError`` for an unknown session, ``ValueError`` for a bad range or
    ``every`` (both at the call, not at the first ``next``); ``ValueError`` from the codec
    if a stored chunk is corrupt.
    """
    _check_query(from_s, to_s, every)
    with session_factory() as db:
        row = db.get(TrainingSession, session_id)
        if row is None:
            raise LookupError(f"no session {session_id}")
        t0 = row.engine_t0_s
    if t0 is None:
        return iter(())
    return _pieces(session_factory, session_id, t0, from_s, to_s, every, piece_samples)


def _pieces(
    factory: Callable[[], Session],
    session_id: int,
    t0: float,
    from_s: float | None,
    to_s: float | None,
    every: int,
    piece_samples: int,
) -> Iterator[TelemetryTable]:
    held: list[FloatArray] = []
    n_held = 0
    taken = 0  # samples in the range so far: decimation counts from the range's first
    after_seq = -1
    while True:
        query = select(TelemetryChunk.seq_first, TelemetryChunk.data).where(
            TelemetryChunk.session_id == session_id, TelemetryChunk.seq_first > after_seq
        )
        if from_s is not None:
            query = query.where(TelemetryChunk.t_last_s >= from_s - _T_SLACK_S)
        if to_s is not None:
            query = query.where(TelemetryChunk.t_first_s < to_s + _T_SLACK_S)
        with factory() as db:
            page = db.execute(query.order_by(TelemetryChunk.seq_first).limit(PAGE_CHUNKS)).all()
        if not page:
            break
        after_seq = page[-1].seq_first
        rows = decode_chunks([blob for _, blob in page])
        t = np.round(rows[:, T_COLUMN] - t0, 9)
        rows[:, T_COLUMN] = t
        if from_s is not None or to_s is not None:
            keep = np.ones(len(rows), dtype=bool)
            if from_s is not None:
                keep &= t >= from_s
            if to_s is not None:
                keep &= t < to_s
            rows = rows[keep]
        start = (-taken) % every
        taken += len(rows)
        rows = rows[start::every]
        if len(rows):
            held.append(rows)
            n_held += len(rows)
        if n_held >= piece_samples:
            yield TelemetryTable.from_rows(np.concatenate(held))
            held, n_held = [], 0
        if len(page) < PAGE_CHUNKS:
            break
    if held:
        yield TelemetryTable.from_rows(np.concatenate(held))


def read_telemetry(
    session_factory: Callable[[], Session],
    session_id: int,
    from_s: float | None = None,
    to_s: float | None = None,
    every: int = 1,
) -> TelemetryTable:
    """The same as :func:`iter_telemetry`, in one table (for windows that fit in memory)."""
    pieces = list(iter_telemetry(session_factory, session_id, from_s, to_s, every))
    if not pieces:
        return TelemetryTable({name: np.empty(0) for name in COLUMNS})
    return TelemetryTable(
        {name: np.concatenate([p.columns[name] for p in pieces]) for name in COLUMNS}
    )


def prefetched(pieces: Iterable[TelemetryTable], depth: int = 2) -> Iterator[TelemetryTable]:
    """``pieces`` produced in a thread of their own, ``depth`` ahead of the consumer.

    The writers overlap reading and decoding the next piece (zlib and SQLite release the
    GIL) with formatting this one (pyarrow does too): on two cores a 10-minute CSV export
    takes about the longer of the two instead of their sum. An exception in the producer
    is raised in the consumer; closing the consumer early stops the producer.
    """
    box: queue.Queue[tuple[str, Any]] = queue.Queue(depth)
    stop = threading.Event()

    def offer(item: tuple[str, Any]) -> bool:
        while not stop.is_set():
            try:
                box.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def produce() -> None:
        try:
            for piece in pieces:
                if not offer(("piece", piece)):
                    return
            offer(("end", None))
        except BaseException as exc:  # handed over, raised in the consumer
            offer(("error", exc))

    worker = threading.Thread(target=produce, name="telemetry-prefetch", daemon=True)
    worker.start()
    try:
        while True:
            kind, item = box.get()
            if kind == "end":
                return
            if kind == "error":
                raise item
            yield item
    finally:
        stop.set()
        worker.join()


def _csv_body(table: TelemetryTable) -> bytes:
    arrays = [
        pa.array(table.columns[name].astype(kind.to_pandas_dtype()), type=kind)
        for name, kind in zip(COLUMNS, _ARROW_TYPES, strict=True)
    ]
    out = io.BytesIO()
    options = pa_csv.WriteOptions(include_header=False)
    pa_csv.write_csv(pa.Table.from_arrays(arrays, names=list(COLUMNS)), out, options)
    return out.getvalue()


def csv_stream(pieces: Iterable[TelemetryTable]) -> Iterator[bytes]:
    """CSV: a header line of the column names, then one line a sample, piece by piece.

    ``seq``, ``state`` and ``fault`` are integers; NaN and infinities read ``nan``/``inf``.
    """
    yield (",".join(EXPORT_COLUMNS) + "\n").encode()
    for piece in prefetched(pieces):
        if len(piece):
            yield _csv_body(piece)


def json_stream(pieces: Iterable[TelemetryTable], session_id: int) -> Iterator[bytes]:
    """JSON ``{"session_id": …, "columns": [names], "rows": [[values], …]}``, streamed.

    A list of rows (the column names once, up front) rather than a dict of columns: it
    streams a piece at a time and reads like the CSV. NaN and infinities become ``null``.
    """
    head = {"session_id": session_id, "columns": list(EXPORT_COLUMNS)}
    yield (json.dumps(head)[:-1] + ', "rows": [').encode()
    first = True
    for piece in prefetched(pieces):
        if not len(piece):
            continue
        # The CSV lines are JSON arrays already but for the brackets (numbers only, no
        # quotes); JSON has no nan/inf.
        body = _csv_body(piece).rstrip(b"\n")
        body = body.replace(b"-inf", b"null").replace(b"inf", b"null").replace(b"nan", b"null")
        yield (b"\n[" if first else b",\n[") + body.replace(b"\n", b"],\n[") + b"]"
        first = False
    yield b"\n]}\n"
