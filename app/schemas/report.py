"""Reports at the API edge: the analysis dataclasses of :mod:`engine.analysis` and
:mod:`app.reports.trends` are the schema (pydantic reads stdlib dataclasses), wrapped in
replies that say what they were computed with."""

from __future__ import annotations

import datetime as dt
from typing import Annotated

from fastapi import Query
from pydantic import BaseModel, Field

from app.reports.trends import TrendPoint
from engine.analysis import (
    Push,
    PushParams,
    RouteSegment,
    SegmentClass,
    SegmentParams,
    SideSummary,
    Symmetry,
)


class AnalysisInfo(BaseModel):
    version: int = Field(description="bumped whenever a figure's definition changes")
    analysis_rate_hz: float = Field(examples=[200.0])
    source_rate_hz: float = Field(examples=[1000.0], description="the loop's recording rate")
    source_samples: int
    push_parameters: PushParams
    segment_parameters: SegmentParams


class SessionFigures(BaseModel):
    """Session-level figures; times [s], distances [m], speeds [m/s]."""

    recorded_s: float
    running_s: float
    distance_m: float
    mean_speed_mps: float
    peak_speed_mps: float
    fidelity_rms_pct: float | None = Field(
        description="RMS roller speed − virtual wheel speed over mean virtual speed [%]"
    )
    route_time_s: float | None = Field(
        description="first running sample to the scenario's last goal; null if not reached"
    )
    left: SideSummary
    right: SideSummary
    symmetry: Symmetry


class ReportEventOut(BaseModel):
    at: dt.datetime
    t_s: float | None
    kind: str
    message: str


class PushesReply(BaseModel):
    """``GET /api/sessions/{id}/pushes``: every push, the segments and the figures."""

    session_id: int = Field(examples=[12])
    state: str = Field(examples=["completed"])
    analysis: AnalysisInfo
    figures: SessionFigures
    segments: list[RouteSegment]
    segment_classes: list[SegmentClass] = Field(
        description="the segments summed per slope class and surface"
    )
    pushes: list[Push]
    goals_reached: list[ReportEventOut]
    faults: list[ReportEventOut]


class TrendsReply(BaseModel):
    """``GET /api/patients/{id}/trends``: one point per analysed session, oldest first,
    and the same figures as series (``metrics``) for plotting."""

    patient_id: int
    identifier: str
    full_name: str
    analysis_version: int
    points: list[TrendPoint]
    metrics: dict[str, list[float | None]] = Field(
        examples=[{"push_frequency_per_min": [31.5, 33.0], "mean_speed_mps": [0.98, 1.05]}]
    )


PowerThreshold = Annotated[
    float,
    Query(
        ge=PushParams().onset_power_w,
        le=2000.0,
        allow_inf_nan=False,
        description="a push must reach this rim power [W] (default 20; worklab uses 50); "
        "it starts and ends where the power crosses the 5 W onset",
    ),
]
