"""Everything a session's report shows, gathered from the database and the analysis.

:func:`build_session_report` reads the session with its patient, wheelchair and scenario,
its events, and its telemetry (reduced to 200 Hz, :mod:`app.reports.load`), runs
:func:`engine.analysis.analyse_session` on it, and returns a :class:`SessionReport`: plain
values the PDF, CSV and JSON writers render without touching the database. Plot series are
decimated to at most ``PLOT_POINTS`` points (per bucket the min and max of the speed,
the rim powers and the motor torques kept, so none of their peaks disappears).
"""

from __future__ import annotations

import datetime as dt
import importlib.metadata
import itertools
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from sqlalchemy import select
from sqlalchemy.orm import Session

from app.db.models import SessionEvent, TrainingSession
from app.reports.load import ReducedTelemetry, load_reduced
from app.services.scenarios import built
from engine.analysis import PushParams, SegmentParams, SessionMetrics, SessionSignals
from engine.analysis import analyse_session as run_analysis
from engine.analysis.pushes import RimSignals
from engine.analysis.session import rim_signals
from engine.scenario import Scenario

F64 = NDArray[np.float64]
PLOT_POINTS = 3000


def software_version() -> str:
    try:
        return importlib.metadata.version("wheelsim")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


@dataclass(frozen=True)
class PatientInfo:
    id: int
    identifier: str
    full_name: str
    body_mass_kg: float


@dataclass(frozen=True)
class WheelchairInfo:
    name: str
    chair_mass_kg: float
    wheel_radius_m: float
    rim_radius_m: float
    track_width_m: float
    com_offset_m: float
    yaw_inertia_kgm2: float | None


@dataclass(frozen=True)
class SessionInfo:
    id: int
    state: str
    scheduled_at: dt.datetime
    started_at: dt.datetime | None
    ended_at: dt.datetime | None
    mode: str
    controller: str
    rider: str | None
    notes: str
    samples: int
    lost_samples: int


@dataclass(frozen=True)
class ScenarioInfo:
    name: str
    title: str
    length_m: float | None
    max_grade_pct: float | None
    max_cross_slope_pct: float | None
    goals: tuple[tuple[str, float, float, float], ...]
    """(name, x_m, y_m, radius_m) of each goal."""


@dataclass(frozen=True)
class ReportEvent:
    """One session event; ``t_s`` session-relative [s] (None before the first sample)."""

    at: dt.datetime
    t_s: float | None
    kind: str
    message: str
    goal: str | None = None
    """The goal's name for a ``goal`` event."""


@dataclass(frozen=True)
class PlotSeries:
    """Decimated series for the plots, all the same length; time [s], speeds [m/s] (the
    virtual chair's centre and each roller), roller motor torques [N·m], rim power [W],
    position [m] and terrain pitch [deg]."""

    t_s: F64
    speed_mps: F64
    speed_left_mps: F64
    speed_right_mps: F64
    motor_left_nm: F64
    motor_right_nm: F64
    power_left_w: F64
    power_right_w: F64
    x_m: F64
    y_m: F64
    pitch_deg: F64


@dataclass(frozen=True)
class SessionReport:
    """A session's report as plain values (see the module docstring)."""

    session: SessionInfo
    patient: PatientInfo
    wheelchair: WheelchairInfo | None
    scenario: ScenarioInfo
    metrics: SessionMetrics
    events: tuple[ReportEvent, ...]
    series: PlotSeries
    terrain_scenario: Scenario | None
    """The built scenario, for the route map's terrain (None if it no longer builds)."""
    source_rate_hz: float
    source_samples: int
    software_version: str = field(default_factory=software_version)
    generated_at: dt.datetime = field(default_factory=lambda: dt.datetime.now(dt.UTC))

    @property
    def goals_reached(self) -> tuple[ReportEvent, ...]:
        return tuple(e for e in self.events if e.kind == "goal")

    @property
    def faults(self) -> tuple[ReportEvent, ...]:
        return tuple(e for e in self.events if e.kind in ("fault", "estop"))

    @property
    def goal_names_reached(self) -> tuple[str, ...]:
        """The scenario's goals that were reached, in the scenario's order."""
        reached = {e.goal for e in self.goals_reached}
        return tuple(g[0] for g in self.scenario.goals if g[0] in reached)

    @property
    def route_time_s(self) -> float | None:
        """Time from the first running sample to the scenario's last goal, if reached."""
        goals = self.scenario.goals
        if not goals:
            return None
        last = goals[-1][0]
        first_run = self.metrics.segments[0].start_s if self.metrics.segments else None
        for e in self.goals_reached:
            if e.goal == last and e.t_s is not None:
                return e.t_s - (first_run or 0.0)
        return None


def decimate(
    t: F64, columns: dict[str, F64], keys: tuple[str, ...], points: int = PLOT_POINTS
) -> dict[str, F64]:
    """Every column at ≤ ``points`` samples, so that no peak or dip of a ``keys`` column
    disappears: the series is cut into buckets and each bucket keeps, in time order, the
    samples where each key column is lowest and highest; the other columns are taken at
    the same samples."""
    n = len(t)
    if n <= points:
        return {"t_s": t, **columns}
    buckets = max(1, points // (2 * len(keys)))
    edges = np.linspace(0, n, buckets + 1).astype(np.intp)
    keep = np.zeros(n, dtype=bool)
    for name in keys:
        values = columns[name]
        for a, z in itertools.pairwise(edges.tolist()):
            if z > a:
                seg = values[a:z]
                keep[a + int(np.argmin(seg))] = True
                keep[a + int(np.argmax(seg))] = True
    idx = np.flatnonzero(keep)
    return {"t_s": t[idx], **{k: v[idx] for k, v in columns.items()}}


def _signals(red: ReducedTelemetry, scenario: Scenario | None) -> SessionSignals:
    c = red.columns
    if scenario is not None:
        surface = scenario.terrain.surface_indices(c["x_m"], c["y_m"]).astype(np.int_)
        names = scenario.terrain.surface_names
    else:
        surface, names = np.zeros(len(red), dtype=np.int_), ("unknown",)
    return SessionSignals(
        rate_hz=red.rate_hz,
        t_s=c["t_s"],
        running=c["running"] > 0.5,
        x_m=c["x_m"],
        y_m=c["y_m"],
        pitch_rad=c["pitch_rad"],
        roll_rad=c["roll_rad"],
        speed_left_mps=c["speed_left_mps"],
        speed_right_mps=c["speed_right_mps"],
        target_left_mps=c["target_left_mps"],
        target_right_mps=c["target_right_mps"],
        force_left_n=c["force_left_n"],
        force_right_n=c["force_right_n"],
        surface=surface,
        surface_names=names,
    )


def _series(red: ReducedTelemetry, sig: SessionSignals, rims: dict[str, RimSignals]) -> PlotSeries:
    c = red.columns
    cols = decimate(
        sig.t_s,
        {
            "speed_mps": (sig.target_left_mps + sig.target_right_mps) / 2.0,
            "speed_left_mps": sig.speed_left_mps,
            "speed_right_mps": sig.speed_right_mps,
            "motor_left_nm": c["motor_left_nm"],
            "motor_right_nm": c["motor_right_nm"],
            "power_left_w": rims["left"].power_w,
            "power_right_w": rims["right"].power_w,
            "x_m": c["x_m"],
            "y_m": c["y_m"],
            "pitch_deg": np.degrees(c["pitch_rad"]),
        },
        keys=("speed_mps", "power_left_w", "power_right_w", "motor_left_nm", "motor_right_nm"),
    )
    return PlotSeries(**cols)


def _built_or_none(row: TrainingSession) -> Scenario | None:
    try:
        return built(row.scenario)
    except (ValueError, OSError):
        return None  # a scenario that no longer builds: the report goes on without a map


def build_session_report(
    session_factory: Callable[[], Session],
    session_id: int,
    push_params: PushParams | None = None,
    segment_params: SegmentParams | None = None,
    timings_s: dict[str, float] | None = None,
) -> SessionReport:
    """The report of one session. Raises ``LookupError`` for an unknown session.
    ``timings_s``, if given, receives the wall time of each phase [s] (for the bench)."""
    pp = push_params or PushParams()
    clock = time.perf_counter()

    def lap(name: str) -> None:
        nonlocal clock
        now = time.perf_counter()
        if timings_s is not None:
            timings_s[name] = now - clock
        clock = now

    with session_factory() as db:
        row = db.get(TrainingSession, session_id)
        if row is None:
            raise LookupError(f"no session {session_id}")
        info = _session_info(row)
        patient = PatientInfo(
            row.patient.id, row.patient.identifier, row.patient.full_name, row.patient.body_mass_kg
        )
        chair = row.wheelchair
        wheelchair = (
            None
            if chair is None
            else WheelchairInfo(
                chair.name,
                chair.chair_mass_kg,
                chair.wheel_radius_m,
                chair.rim_radius_m,
                chair.track_width_m,
                chair.com_offset_m,
                chair.yaw_inertia_kgm2,
            )
        )
        scenario = _built_or_none(row)
        scenario_info = ScenarioInfo(
            name=row.scenario.name,
            title=row.scenario.title or row.scenario.name,
            length_m=scenario.length_m if scenario else None,
            max_grade_pct=scenario.max_grade_pct if scenario else None,
            max_cross_slope_pct=scenario.max_cross_slope_pct if scenario else None,
            goals=tuple((g.name, g.x_m, g.y_m, g.radius_m) for g in scenario.goals)
            if scenario
            else (),
        )
        events = tuple(
            ReportEvent(
                e.at,
                e.t_s,
                e.kind,
                e.message,
                str(e.data["goal"]) if isinstance(e.data, dict) and "goal" in e.data else None,
            )
            for e in db.scalars(
                select(SessionEvent)
                .where(SessionEvent.session_id == session_id)
                .order_by(SessionEvent.id)
            )
        )
    lap("read_session_s")
    red = load_reduced(session_factory, session_id)
    lap("read_telemetry_s")
    sig = _signals(red, scenario)
    rims = rim_signals(sig, pp)
    metrics = run_analysis(sig, pp, segment_params, rims)
    series = _series(red, sig, rims)
    lap("analyse_s")
    return SessionReport(
        session=info,
        patient=patient,
        wheelchair=wheelchair,
        scenario=scenario_info,
        metrics=metrics,
        events=events,
        series=series,
        terrain_scenario=scenario,
        source_rate_hz=red.source_rate_hz,
        source_samples=red.source_samples,
    )


def _session_info(row: TrainingSession) -> SessionInfo:
    return SessionInfo(
        id=row.id,
        state=row.state,
        scheduled_at=row.scheduled_at,
        started_at=row.started_at,
        ended_at=row.ended_at,
        mode=row.mode,
        controller=row.controller,
        rider=row.rider,
        notes=row.notes,
        samples=row.samples,
        lost_samples=row.lost_samples,
    )
