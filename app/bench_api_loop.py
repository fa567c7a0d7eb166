"""The loop's timing from a session's recorded telemetry, for ``wheelsim bench api``.

:func:`loop_figures` is pure (arrays in, :class:`LoopFigures` out); :func:`window_figures`
reads the stored chunks of time windows (:mod:`app.telemetry_query`) and applies it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class LoopFigures:
    """The loop's timing over one window of recorded telemetry.

    Jitter is ``|period − nominal|`` of consecutive wake-ups [µs]. ``missed`` counts ticks
    that woke more than a period late, slots the loop skipped after an overrun and samples
    missing from ``seq``; ``overruns`` are ticks whose work ended past the next deadline.
    """

    from_s: float
    to_s: float
    ticks: int
    p50_us: float
    p99_us: float
    p999_us: float
    max_us: float
    late_ticks: int
    skipped_slots: int
    seq_gaps: int
    overruns: int
    exec_p99_us: float
    running_share: float

    @property
    def missed(self) -> int:
        return self.late_ticks + self.skipped_slots + self.seq_gaps

    def as_dict(self) -> dict[str, Any]:
        return {
            "window_s": [self.from_s, self.to_s],
            "ticks": self.ticks,
            "jitter_us": {
                "p50": self.p50_us,
                "p99": self.p99_us,
                "p999": self.p999_us,
                "max": self.max_us,
            },
            "missed": self.missed,
            "late_ticks": self.late_ticks,
            "skipped_slots": self.skipped_slots,
            "seq_gaps": self.seq_gaps,
            "overruns": self.overruns,
            "exec_p99_us": self.exec_p99_us,
            "running_share": self.running_share,
        }


def skipped_slots(lateness_us: FloatArray, exec_us: FloatArray, period_us: float) -> FloatArray:
    """Slots the loop skipped after each tick but the last (the loop never catches up in a
    burst: a tick that ends past the deadline after next jumps to the latest slot).

    A tick ending ``reach = lateness + exec`` after its own deadline skips
    ``floor(reach / period) − 1`` slots when ``reach > 2 periods``. ``exec_us`` stops before
    the telemetry write, so a skip within a few µs of that threshold may be missed.
    """
    reach_us = lateness_us[:-1] + exec_us[:-1]
    skipped: FloatArray = np.where(
        reach_us > 2.0 * period_us, np.floor(reach_us / period_us) - 1.0, 0.0
    )
    return skipped


def wake_times_us(
    seq: FloatArray, lateness_us: FloatArray, exec_us: FloatArray, period_us: float
) -> FloatArray:
    """Each tick's wake-up time after the first tick's [µs], rebuilt from its deadline:
    one slot per ``seq`` step plus the skipped slots, plus its lateness."""
    if len(seq) == 0:
        return np.empty(0)
    skipped = skipped_slots(lateness_us, exec_us, period_us)
    slots = (seq - seq[0]) + np.concatenate(([0.0], np.cumsum(skipped)))
    wake: FloatArray = slots * period_us + (lateness_us - lateness_us[0])
    return wake


def loop_figures(
    seq: FloatArray,
    lateness_us: FloatArray,
    exec_us: FloatArray,
    period_us: float,
    running: NDArray[np.bool_] | None = None,
    window_s: tuple[float, float] = (float("nan"), float("nan")),
) -> LoopFigures:
    """Timing figures from per-tick telemetry in ``seq`` order.

    Tick ``i`` woke ``lateness_us[i]`` after its deadline, and deadlines are one period
    apart, so ``period_i − nominal = lateness_i − lateness_{i−1}``, plus a period for every
    slot skipped in between (:func:`skipped_slots`). Pairs across a ``seq`` gap are left
    out.
    """
    seq = np.asarray(seq, dtype=np.float64)
    late = np.asarray(lateness_us, dtype=np.float64)
    work = np.asarray(exec_us, dtype=np.float64)
    share = float(np.mean(running)) if running is not None and len(running) else float("nan")
    if len(seq) < 2:
        nan = float("nan")
        return LoopFigures(*window_s, len(seq), nan, nan, nan, nan, 0, 0, 0, 0, nan, share)
    step = np.diff(seq)
    skipped = skipped_slots(late, work, period_us)
    joined = step == 1.0
    jitter = np.abs(np.diff(late) + skipped * period_us)[joined]
    p50, p99, p999 = np.quantile(jitter, (0.5, 0.99, 0.999), method="higher")
    return LoopFigures(
        from_s=window_s[0],
        to_s=window_s[1],
        ticks=len(seq),
        p50_us=float(p50),
        p99_us=float(p99),
        p999_us=float(p999),
        max_us=float(jitter.max()),
        late_ticks=int(np.sum(late > period_us)),
        skipped_slots=int(np.sum(skipped[joined])),
        seq_gaps=int(np.sum(step[step > 1.0] - 1.0)),
        overruns=int(np.sum(late + work > period_us)),
        exec_p99_us=float(np.quantile(work, 0.99, method="higher")),
        running_share=share,
    )


def ratio(load: float, idle: float) -> float:
    if idle > 0.0:
        return load / idle
    return float("inf") if load > 0.0 else float("nan")


@dataclass(frozen=True)
class Window:
    """A phase: from an engine-clock instant (``t_s`` of ``/api/health``, read while the
    server was quiet) for a wall-clock duration measured by the bench."""

    from_engine_t_s: float
    duration_s: float


def window_figures(
    db_url: str, session_id: int, windows: list[Window], rate_hz: float
) -> list[LoopFigures]:
    """Figures of each window from the session's stored telemetry (LookupError: none).

    The engine's ``t_s`` advances one period per tick, so it falls behind the wall clock by
    every skipped slot; a window therefore ends where the ticks' rebuilt wake-up times
    (:func:`wake_times_us`) reach its wall-clock duration. Its bounds in the result are
    session-relative ``t_s``.
    """
    from app.db.engine import make_engine, make_session_factory
    from app.db.models import TrainingSession
    from app.telemetry_query import read_telemetry
    from engine.codes import STATE_CODES

    period_us = 1e6 / rate_hz
    engine = make_engine(db_url)
    try:
        factory = make_session_factory(engine)
        with factory() as db:
            row = db.get(TrainingSession, session_id)
            t0 = row.engine_t0_s if row is not None else None
        if t0 is None:
            raise LookupError(f"session {session_id} recorded no telemetry")
        out = []
        for w in windows:
            start = round(w.from_engine_t_s - t0, 9)
            # Ticks of a wall-clock span cover at most that span of the tick clock.
            tab = read_telemetry(factory, session_id, start, start + w.duration_s).columns
            seq, late, work = tab["seq"], tab["lateness_us"], tab["exec_us"]
            keep = wake_times_us(seq, late, work, period_us) < 1e6 * w.duration_s
            end = float(tab["t_s"][keep][-1]) if keep.any() else start
            running = tab["state"][keep] == STATE_CODES["running"]
            out.append(
                loop_figures(seq[keep], late[keep], work[keep], period_us, running, (start, end))
            )
        return out
    finally:
        engine.dispose()


def fault_events(db_url: str, session_id: int) -> list[str]:
    """The session's ``fault`` events as ``"t = 12.345 s: message"`` (t session-relative)."""
    from sqlalchemy import select

    from app.db.engine import make_engine, make_session_factory
    from app.db.models import SessionEvent

    engine = make_engine(db_url)
    try:
        with make_session_factory(engine)() as db:
            rows = db.scalars(
                select(SessionEvent)
                .where(SessionEvent.session_id == session_id, SessionEvent.kind == "fault")
                .order_by(SessionEvent.id)
            ).all()
            return [f"t = {'?' if r.t_s is None else f'{r.t_s:.3f}'} s: {r.message}" for r in rows]
    finally:
        engine.dispose()
