"""``wheelsim bench telemetry``: what recording costs — bytes per sample, insert rate, export.

The telemetry is made realistic, not random: the headless rendered loop
(:func:`app.simulation.simulate`) runs ``SEGMENT_S`` of ``mixed_course`` with its default
rider (pushes, turns, slopes; the rider is active throughout that stretch), and the segment
is repeated, seq and the engine clock running on, to the requested length. Wheel speeds
get the live loop's measurement noise (the rim travel quantised to the roller encoder's
step, differenced and low-passed as an observer would); the platform follows the slope;
loop lateness and execution times are noisy microseconds as the loop measures them.
Samples are fed to the real :class:`~app.services.recorder.SessionRecorder` in drains of
``flush_s`` worth (1 kHz) into a temporary SQLite file, flushed back to back. Then:

- size: the database file after a WAL checkpoint, per sample and per hour (MB = 10⁶ B),
  against the 200 MB/h target; the packed blobs alone beside it;
- insert: samples per second through ``flush()`` (drain, pack, one transaction);
- export: CSV of the first 10 minutes streamed through :func:`csv_stream` (median of
  ``repeat`` runs; linearly scaled when fewer minutes were recorded), against 2 s.
"""

from __future__ import annotations

import argparse
import datetime as dt
import statistics
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from sqlalchemy import func, select, text

from app.db.engine import make_engine, make_session_factory
from app.db.models import Base, Patient, Scenario, TelemetryChunk, TrainingSession
from app.services.recorder import SessionRecorder
from app.telemetry_query import csv_stream, iter_telemetry
from engine.codes import TELEMETRY_FIELDS

SEGMENT_S = 90.0
RATE_HZ = 1000.0
TARGET_MB_PER_HOUR = 200.0
TARGET_CSV_10MIN_S = 2.0
FLUSH_S = 0.25
T_START_S = 37.25
"""Engine clock at the session's first sample (homing and calibration came first)."""


def synthesise(seconds: float, seed: int = 0) -> NDArray[np.float64]:
    """Rows ``(seq, *TELEMETRY_FIELDS)`` at 1 kHz: a simulated segment, repeated."""
    from scipy.signal import lfilter

    from app.simulation import simulate
    from engine.params import SimParams
    from engine.rider_profile import load_rider
    from engine.scenario import load_scenario

    params = SimParams()
    scenario = load_scenario("mixed_course")
    rider = load_rider(scenario.default_rider)
    res = simulate(params, scenario, rider, SEGMENT_S, seed, reference_substeps=1)
    rec = res.recording
    dt_s = 1.0 / RATE_HZ
    step_m = params.rig.encoder_step_m
    rng = np.random.default_rng(seed)
    m = rec.ticks

    def measured(speed_mps: NDArray[np.float64]) -> NDArray[np.float64]:
        counts = np.round(np.cumsum(speed_mps * dt_s) / step_m)
        raw = np.diff(counts, prepend=0.0) * step_m / dt_s
        return np.asarray(lfilter([0.1], [1.0, -0.9], raw), dtype=np.float64)

    segment = {
        "x_m": rec["x_m"],
        "y_m": rec["y_m"],
        "heading_rad": rec["heading_rad"],
        "pitch_rad": rec["pitch_rad"],
        "roll_rad": rec["roll_rad"],
        "speed_left_mps": measured(rec["wheel_left_mps"]),
        "speed_right_mps": measured(rec["wheel_right_mps"]),
        "target_left_mps": rec["target_left_mps"],
        "target_right_mps": rec["target_right_mps"],
        "motor_left_nm": rec["motor_left_nm"],
        "motor_right_nm": rec["motor_right_nm"],
        "force_left_n": rec["est_force_left_n"],
        "force_right_n": rec["est_force_right_n"],
        "hand_left_nm": rec["hand_left_nm"],
        "hand_right_nm": rec["hand_right_nm"],
        "platform_pitch_rad": rec["pitch_rad"],
        "platform_roll_rad": rec["roll_rad"],
    }
    n = round(seconds * RATE_HZ)
    reps = -(-n // m)
    rows = np.empty((n, 1 + len(TELEMETRY_FIELDS)))
    rows[:, 0] = np.arange(n)
    rows[:, 1] = T_START_S + np.cumsum(np.full(n, dt_s))  # the loop's clock adds dt a tick
    for i, name in enumerate(TELEMETRY_FIELDS, start=1):
        if name in segment:
            rows[:, i] = np.tile(segment[name], reps)[:n]
    col = {name: i for i, name in enumerate(TELEMETRY_FIELDS, start=1)}
    rows[:, col["state"]] = 3.0  # running
    rows[:, col["fault"]] = 0.0
    # The loop measures in ns and reports µs: values to the nanosecond.
    rows[:, col["lateness_us"]] = np.round(np.abs(rng.normal(8.0, 15.0, n)), 3)
    rows[:, col["exec_us"]] = np.round(9.0 + rng.gamma(2.0, 1.5, n), 3)
    return rows


class _Replay:
    """A telemetry source handing out ``per_drain`` rows a call, as the ring would."""

    def __init__(self, rows: NDArray[np.float64], per_drain: int) -> None:
        self.rows, self.per_drain, self.pos = rows, per_drain, 0
        self.lost_samples = 0

    def drain_telemetry(self) -> list[tuple[float, ...]]:
        part = self.rows[self.pos : self.pos + self.per_drain]
        self.pos += len(part)
        return [tuple(r) for r in part.tolist()]


@dataclass(frozen=True)
class TelemetryBench:
    minutes: float
    samples: int
    chunks: int
    db_bytes: int
    bytes_per_sample: float
    blob_bytes_per_sample: float
    mb_per_hour: float
    size_ratio_to_target: float
    insert_samples_per_s: float
    insert_realtime_factor: float
    flush_ms_median: float
    flush_ms_max: float
    csv_minutes: float
    csv_bytes: int
    csv_s_runs: tuple[float, ...]
    csv_10min_s: float
    csv_ratio_to_target: float

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["target_mb_per_hour"] = TARGET_MB_PER_HOUR
        out["target_csv_10min_s"] = TARGET_CSV_10MIN_S
        return out


@dataclass(frozen=True)
class RecordedSession:
    """A synthetic session recorded through the real recorder into a SQLite file."""

    session_id: int
    samples: int
    flush_s: tuple[float, ...]


def record_synthetic_session(
    factory: Callable[[], Any],
    rows: NDArray[np.float64],
    progress: Callable[[float], None] | None = None,
    scenario_name: str = "mixed_course",
) -> RecordedSession:
    """A running session (of patient ``BENCH`` on the built-in ``scenario_name``, both made
    if missing), with ``rows`` recorded into it
    through :class:`SessionRecorder` in drains of ``FLUSH_S`` worth, flushed back to back."""
    from engine.scenario import load_scenario

    built_in = load_scenario(scenario_name)
    with factory() as db:
        patient = db.scalar(select(Patient).where(Patient.identifier == "BENCH"))
        if patient is None:
            patient = Patient(identifier="BENCH", full_name="Bench", body_mass_kg=75.0)
            db.add(patient)
        scenario = db.scalar(select(Scenario).where(Scenario.name == scenario_name))
        if scenario is None:
            scenario = Scenario(
                name=scenario_name,
                title=built_in.title,
                builtin=True,
                document=built_in.source,
            )
            db.add(scenario)
        db.flush()
        row = TrainingSession(
            patient_id=patient.id,
            scenario_id=scenario.id,
            scheduled_at=dt.datetime.now(dt.UTC),
            started_at=dt.datetime.now(dt.UTC),
            state="running",
        )
        db.add(row)
        db.commit()
        sid = row.id
    n = len(rows)
    source = _Replay(rows, round(FLUSH_S * RATE_HZ))
    recorder = SessionRecorder(source, factory, flush_s=FLUSH_S)
    recorder.attach(sid)
    source.pos = 0  # attach drained (and dropped) one handful: begin afresh
    flush_s: list[float] = []
    while source.pos < n:
        t0 = time.perf_counter()
        recorder.flush()
        flush_s.append(time.perf_counter() - t0)
        if progress is not None and len(flush_s) % 100 == 0:
            progress(source.pos / n)
    counts = recorder.detach()
    assert counts is not None and counts["samples"] == n, counts
    return RecordedSession(sid, n, tuple(flush_s))


def run_bench(
    minutes: float, repeat: int = 3, progress: Callable[[float], None] | None = None
) -> TelemetryBench:
    rows = synthesise(minutes * 60.0)
    n = len(rows)
    with tempfile.TemporaryDirectory(prefix="wheelsim-bench-") as tmp:
        path = Path(tmp) / "bench.db"
        engine = make_engine(f"sqlite:///{path}")
        Base.metadata.create_all(engine)
        factory = make_session_factory(engine)
        recorded = record_synthetic_session(factory, rows, progress)
        sid, flush_s = recorded.session_id, list(recorded.flush_s)
        with engine.connect() as conn:
            conn.execute(text("PRAGMA wal_checkpoint(TRUNCATE)"))
            blob_bytes, chunks = conn.execute(
                select(func.sum(func.length(TelemetryChunk.data)), func.count())
            ).one()
        db_bytes = path.stat().st_size + sum(
            p.stat().st_size for p in path.parent.glob("bench.db-*")
        )
        csv_min = min(minutes, 10.0)
        csv_runs: list[float] = []
        csv_bytes = 0
        for _ in range(repeat):
            t0 = time.perf_counter()
            csv_bytes = sum(
                len(b) for b in csv_stream(iter_telemetry(factory, sid, to_s=csv_min * 60.0))
            )
            csv_runs.append(time.perf_counter() - t0)
        engine.dispose()
    per_sample = db_bytes / n
    mb_h = per_sample * 3600.0 * RATE_HZ / 1e6
    insert_rate = n / sum(flush_s)
    csv_10 = statistics.median(csv_runs) * 10.0 / csv_min
    return TelemetryBench(
        minutes=minutes,
        samples=n,
        chunks=int(chunks),
        db_bytes=db_bytes,
        bytes_per_sample=per_sample,
        blob_bytes_per_sample=int(blob_bytes) / n,
        mb_per_hour=mb_h,
        size_ratio_to_target=mb_h / TARGET_MB_PER_HOUR,
        insert_samples_per_s=insert_rate,
        insert_realtime_factor=insert_rate / RATE_HZ,
        flush_ms_median=1e3 * statistics.median(flush_s),
        flush_ms_max=1e3 * max(flush_s),
        csv_minutes=csv_min,
        csv_bytes=csv_bytes,
        csv_s_runs=tuple(csv_runs),
        csv_10min_s=csv_10,
        csv_ratio_to_target=csv_10 / TARGET_CSV_10MIN_S,
    )


def run(args: argparse.Namespace) -> int:
    """The command: ``wheelsim bench telemetry [--minutes M] [--repeat N] [--json]``."""
    from app.cli.errors import UsageError
    from app.cli.output import print_json, print_table, progress_bar

    if not 0.1 <= args.minutes <= 240.0:
        raise UsageError(f"--minutes = {args.minutes:g} is out of range: allowed 0.1 to 240")
    if not 1 <= args.repeat <= 20:
        raise UsageError(f"--repeat = {args.repeat} is out of range: allowed 1 to 20")
    with progress_bar("bench telemetry", enabled=not args.json) as progress:
        res = run_bench(args.minutes, args.repeat, progress)
    if args.json:
        print_json(res.to_dict())
        return 0
    scaled = "" if res.csv_minutes >= 10.0 else f", scaled from {res.csv_minutes:g} min"
    hour = "measured" if args.minutes >= 60.0 else "extrapolated"
    print_table(
        f"Telemetry recording: {args.minutes:g} min at 1 kHz ({res.samples} samples, "
        f"{res.chunks} chunks) into SQLite",
        ["figure", "value", "target", "ratio to target"],
        [
            ("bytes per sample (database file)", res.bytes_per_sample, "", ""),
            ("bytes per sample (packed blobs)", res.blob_bytes_per_sample, "", ""),
            (
                f"MB per hour ({hour})",
                res.mb_per_hour,
                TARGET_MB_PER_HOUR,
                res.size_ratio_to_target,
            ),
            ("insert, samples per s", res.insert_samples_per_s, "", ""),
            ("insert, × real time", res.insert_realtime_factor, "", ""),
            ("flush ms, median", res.flush_ms_median, "", ""),
            ("flush ms, max", res.flush_ms_max, "", ""),
            (
                f"CSV export of 10 min, s (median of {len(res.csv_s_runs)}{scaled})",
                res.csv_10min_s,
                TARGET_CSV_10MIN_S,
                res.csv_ratio_to_target,
            ),
            ("CSV export, fastest run s", min(res.csv_s_runs), "", ""),
            (f"CSV size of {res.csv_minutes:g} min, MB", res.csv_bytes / 1e6, "", ""),
        ],
    )
    return 0
