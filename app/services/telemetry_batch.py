"""What a drained run of telemetry means for one session: chunks, lost samples, events.

Pure code (no database, no thread): :class:`SessionTrack` carries one attachment's
continuity — the last ``seq`` taken, the engine state and fault code last seen, the engine
time of the session's first sample — and turns each drained block of rows
``(seq, *TELEMETRY_FIELDS)`` into a :class:`TelemetryBatch` of packed chunks and events,
ready for one transaction. Times in chunks and events are session-relative: seconds since
``engine_t0_s``. The recorder (:mod:`app.services.recorder`) owns the thread and the writes.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from app.db.models import utcnow
from app.telemetry_codec import COLUMNS, encode_chunk, split_contiguous
from engine.codes import FAULT_CODES, STATE_CODES

STATE_NAMES = {code: name for name, code in STATE_CODES.items()}
FAULT_NAMES = {code: name for name, code in FAULT_CODES.items()}
T_COL, STATE_COL, FAULT_COL = COLUMNS.index("t_s"), COLUMNS.index("state"), COLUMNS.index("fault")
X_COL, Y_COL = COLUMNS.index("x_m"), COLUMNS.index("y_m")
RUNNING = STATE_CODES["running"]
CHUNK_MAX_SAMPLES = 5000
MAX_GAP_EVENTS = 10
"""Gap events per block; more gaps than this are summed up in one more event."""
_NO_STATE = -999


def state_name(code: int) -> str:
    return STATE_NAMES.get(code, f"unknown ({code})")


def fault_name(code: int) -> str:
    return "none" if code == 0 else FAULT_NAMES.get(code, f"unknown ({code})")


def describe_change(kind: str, old: int | None, new: int) -> tuple[str, dict[str, Any]]:
    """Message and data of a ``state`` or ``fault`` event (``old`` None: the first sample)."""
    if kind == "state":
        was = "" if old is None else f"{state_name(old)} → "
        frm = None if old is None else state_name(old)
        return f"engine {was}{state_name(new)}", {"from": frm, "to": state_name(new), "code": new}
    old = old or 0
    text = f"fault: {fault_name(new)}" if new else f"fault cleared: {fault_name(old)}"
    return text, {"from": fault_name(old), "to": fault_name(new), "code": new}


@dataclass
class TelemetryBatch:
    """One flush's worth for one session: ``chunks`` and ``events`` are insert rows."""

    session_id: int
    chunks: list[dict[str, Any]] = field(default_factory=list)
    events: list[dict[str, Any]] = field(default_factory=list)
    samples: int = 0
    lost: int = 0
    engine_t0_s: float | None = None
    """Set on the batch holding the session's first sample (the session row gets it)."""

    def drop_samples(self, reason: str) -> int:
        """Give up the chunks (counted lost, with an event); returns how many samples."""
        n = self.samples
        if n:
            first = self.chunks[0]
            self.events.append(
                _event_row(
                    self.session_id,
                    first["t_first_s"],
                    first["seq_first"],
                    "telemetry_gap",
                    f"{n} samples dropped: {reason}",
                    {"lost": n},
                )
            )
            self.lost += n
            self.chunks, self.samples = [], 0
        return n


def _event_row(
    session_id: int, t_s: float | None, seq: int, kind: str, message: str, data: dict[str, Any]
) -> dict[str, Any]:
    return {
        "session_id": session_id,
        "at": utcnow(),
        "t_s": t_s,
        "kind": kind,
        "message": message,
        "data": {"seq": seq, **data},
    }


@dataclass
class SessionTrack:
    """One attachment's continuity; :meth:`take` each drained block, in order."""

    session_id: int
    engine_t0_s: float | None = None
    seq_floor: int = -1
    """Samples at or before this seq are stored for the session already: never again."""
    last_seq: int | None = None
    state: int | None = None
    fault: int | None = None
    samples: int = 0
    lost: int = 0
    stale_reported: bool = False
    goals: tuple[tuple[str, float, float, float], ...] = ()
    """The scenario's goals as (name, x_m, y_m, radius_m): each an event when first reached."""
    reached: set[str] = field(default_factory=set)

    def take(self, rows: NDArray[np.float64]) -> TelemetryBatch:
        """Chunks and events for rows ``(seq, *TELEMETRY_FIELDS)`` drained in seq order."""
        batch = TelemetryBatch(self.session_id)
        fresh = rows[:, 0] > (self.seq_floor if self.last_seq is None else self.last_seq)
        if not fresh.all():
            if not self.stale_reported:
                self.stale_reported = True
                self._event(
                    batch,
                    rows[0],
                    "telemetry_gap",
                    "seq went back (engine restarted?):"
                    " samples not after the recorded ones are dropped",
                )
            rows = rows[fresh]
        if len(rows) == 0:
            return batch
        if self.engine_t0_s is None:
            self.engine_t0_s = batch.engine_t0_s = float(rows[0, T_COL])
        self._gaps(batch, rows)
        self._changes(batch, rows)
        self._goals(batch, rows)
        self._pack(batch, rows)
        self.samples += batch.samples
        self.lost += batch.lost
        self.last_seq = int(rows[-1, 0])
        return batch

    def _t_rel(self, row: NDArray[np.float64]) -> float | None:
        t0 = self.engine_t0_s
        return None if t0 is None else float(row[T_COL]) - t0

    def _event(
        self,
        batch: TelemetryBatch,
        row: NDArray[np.float64],
        kind: str,
        message: str,
        **data: Any,
    ) -> None:
        batch.events.append(
            _event_row(self.session_id, self._t_rel(row), int(row[0]), kind, message, data)
        )

    def _gaps(self, batch: TelemetryBatch, rows: NDArray[np.float64]) -> None:
        seq = rows[:, 0]
        head = seq[0] - 1 if self.last_seq is None else self.last_seq
        before = np.concatenate(([head], seq[:-1]))
        idx = np.flatnonzero(seq - before != 1.0)
        for n, i in enumerate(idx):
            first, last = int(before[i]) + 1, int(seq[i]) - 1
            lost = last - first + 1
            batch.lost += lost
            if n < MAX_GAP_EVENTS:
                self._event(
                    batch,
                    rows[i],
                    "telemetry_gap",
                    f"{lost} sample{'' if lost == 1 else 's'} lost (seq {first}…{last})",
                    seq_first=first,
                    seq_last=last,
                    lost=lost,
                )
        if len(idx) > MAX_GAP_EVENTS:
            more = len(idx) - MAX_GAP_EVENTS
            self._event(batch, rows[-1], "telemetry_gap", f"{more} more gaps in this block")

    def _changes(self, batch: TelemetryBatch, rows: NDArray[np.float64]) -> None:
        for col, kind in ((STATE_COL, "state"), (FAULT_COL, "fault")):
            codes = rows[:, col].astype(np.int64)
            known = self.state if kind == "state" else self.fault
            # An attachment's first sample: its state is always an event, its fault if any.
            head = known if known is not None else (_NO_STATE if kind == "state" else 0)
            before = np.concatenate(([head], codes[:-1]))
            for i in np.flatnonzero(codes != before):
                old = None if i == 0 and known is None else int(before[i])
                text, data = describe_change(kind, old, int(codes[i]))
                self._event(batch, rows[i], kind, text, **data)
            if kind == "state":
                self.state = int(codes[-1])
            else:
                self.fault = int(codes[-1])

    def _goals(self, batch: TelemetryBatch, rows: NDArray[np.float64]) -> None:
        """A goal is reached at the first running sample within its radius."""
        if len(self.reached) == len(self.goals):
            return
        running = rows[:, STATE_COL] == RUNNING
        for name, x_m, y_m, radius_m in self.goals:
            if name in self.reached:
                continue
            near = running & (np.hypot(rows[:, X_COL] - x_m, rows[:, Y_COL] - y_m) <= radius_m)
            hits = np.flatnonzero(near)
            if len(hits):
                self.reached.add(name)
                self._event(batch, rows[hits[0]], "goal", f"goal {name!r} reached", goal=name)

    def _pack(self, batch: TelemetryBatch, rows: NDArray[np.float64]) -> None:
        t0 = self.engine_t0_s
        assert t0 is not None  # set by take() before packing
        for part in split_contiguous(rows):
            for i in range(0, len(part), CHUNK_MAX_SAMPLES):
                piece = part[i : i + CHUNK_MAX_SAMPLES]
                try:
                    data = encode_chunk(piece)
                except ValueError as exc:  # e.g. a state code beyond int8: never silently
                    batch.lost += len(piece)
                    self._event(
                        batch,
                        piece[0],
                        "telemetry_gap",
                        f"{len(piece)} samples not recordable: {exc}",
                    )
                    continue
                batch.chunks.append(
                    {
                        "session_id": self.session_id,
                        "seq_first": int(piece[0, 0]),
                        "seq_last": int(piece[-1, 0]),
                        "t_first_s": float(piece[0, T_COL]) - t0,
                        "t_last_s": float(piece[-1, T_COL]) - t0,
                        "count": len(piece),
                        "data": data,
                    }
                )
                batch.samples += len(piece)
