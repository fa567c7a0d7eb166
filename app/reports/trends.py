"""A patient's progress across sessions: one point per analysed session, oldest first.

Each session's figures are computed once and kept in its ``summary["analysis"]`` (with the
analysis version and the push parameters they were computed with), so a trend over many
hour-long sessions costs a database read, not an hour of decoding each. A summary is only
kept for a session that has ended (its telemetry will not change) and only for the default
parameters; a newer :data:`engine.analysis.ANALYSIS_VERSION` recomputes it. Sessions with no
running time (never started, or stopped during homing) are left out of the trend.
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.db.models import Patient, Scenario, TrainingSession
from app.reports.context import PatientInfo, build_session_report
from engine.analysis import ANALYSIS_VERSION, PushParams

ENDED_STATES = ("completed", "aborted", "interrupted")


@dataclass(frozen=True)
class TrendPoint:
    """One session's headline figures. Side figures are the mean of left and right;
    symmetry indices [%] are positive when the left side did more."""

    session_id: int
    date: dt.datetime
    scenario: str
    state: str
    running_s: float
    distance_m: float
    mean_speed_mps: float
    peak_speed_mps: float
    push_frequency_per_min: float
    mean_peak_force_n: float | None
    symmetry_peak_force_pct: float | None
    symmetry_push_count_pct: float | None
    route_time_s: float | None
    fidelity_rms_pct: float | None


@dataclass(frozen=True)
class PatientTrends:
    patient: PatientInfo
    points: tuple[TrendPoint, ...]
    generated_at: dt.datetime = field(default_factory=lambda: dt.datetime.now(dt.UTC))

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["metrics"] = {
            name: [getattr(p, name) for p in self.points]
            for name in (
                "push_frequency_per_min",
                "mean_peak_force_n",
                "mean_speed_mps",
                "symmetry_peak_force_pct",
                "route_time_s",
            )
        }
        return out


def _mean2(a: float | None, b: float | None) -> float | None:
    vals = [v for v in (a, b) if v is not None]
    return sum(vals) / len(vals) if vals else None


def headline(summary: dict[str, Any], route_time_s: float | None) -> dict[str, Any]:
    """The trend figures from a :meth:`SessionMetrics.summary` dict."""
    left, right, sym = summary["left"], summary["right"], summary["symmetry"]
    return {
        "running_s": summary["running_s"],
        "distance_m": summary["distance_m"],
        "mean_speed_mps": summary["mean_speed_mps"],
        "peak_speed_mps": summary["peak_speed_mps"],
        "push_frequency_per_min": (left["push_frequency_per_min"] + right["push_frequency_per_min"])
        / 2.0,
        "mean_peak_force_n": _mean2(left["mean_peak_force_n"], right["mean_peak_force_n"]),
        "symmetry_peak_force_pct": sym["peak_force_pct"],
        "symmetry_push_count_pct": sym["push_count_pct"],
        "route_time_s": route_time_s,
        "fidelity_rms_pct": summary["fidelity_rms_pct"],
    }


def session_headline(
    session_factory: Callable[[], Session], session_id: int, state: str
) -> dict[str, Any]:
    """A session's trend figures, from its cached analysis or computed (and cached if the
    session has ended)."""
    with session_factory() as db:
        row = db.get(TrainingSession, session_id)
        if row is None:
            raise LookupError(f"no session {session_id}")
        cached = (row.summary or {}).get("analysis")
    if (
        isinstance(cached, dict)
        and cached.get("version") == ANALYSIS_VERSION
        and state in ENDED_STATES
    ):
        return dict(cached["headline"])
    report = build_session_report(session_factory, session_id)
    figures = headline(report.metrics.summary(), report.route_time_s)
    if state in ENDED_STATES:
        with session_factory() as db:
            row = db.get(TrainingSession, session_id)
            if row is not None and row.state == state:
                row.summary = {
                    **(row.summary or {}),
                    "analysis": {
                        "version": ANALYSIS_VERSION,
                        "push_params": asdict(PushParams()),
                        "headline": figures,
                    },
                }
                db.commit()
    return figures


def patient_trends(session_factory: Callable[[], Session], patient_id: int) -> PatientTrends:
    """The trend of one patient's ended or running sessions. ``LookupError`` if unknown."""
    with session_factory() as db:
        patient = db.get(Patient, patient_id)
        if patient is None:
            raise LookupError(f"no patient {patient_id}")
        info = PatientInfo(patient.id, patient.identifier, patient.full_name, patient.body_mass_kg)
        rows = db.execute(
            select(
                TrainingSession.id,
                TrainingSession.state,
                TrainingSession.started_at,
                TrainingSession.samples,
                Scenario.title,
                Scenario.name,
            )
            .join(Scenario, Scenario.id == TrainingSession.scenario_id)
            .where(TrainingSession.patient_id == patient_id)
            .where(TrainingSession.started_at.is_not(None))
            .order_by(TrainingSession.started_at, TrainingSession.id)
        ).all()
    points: list[TrendPoint] = []
    for sid, state, started, samples, title, name in rows:
        if not samples or started is None:
            continue
        figures = session_headline(session_factory, sid, state)
        if not figures["running_s"]:
            continue
        points.append(
            TrendPoint(
                session_id=sid,
                date=started,
                scenario=title or name,
                state=state,
                **figures,
            )
        )
    return PatientTrends(info, tuple(points))
