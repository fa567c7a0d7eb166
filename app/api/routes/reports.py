"""Session reports and patient trends: ``/api/sessions/{id}/report.pdf|report.csv|report.json``,
``/api/sessions/{id}/pushes``, ``/api/patients/{id}/trends`` and ``trends.pdf``.

A report is computed from the whole recording (an hour takes a couple of seconds: see
``wheelsim bench report``), so at most ``MAX_CONCURRENT_BUILDS`` are built at once; a
request that waits longer than ``BUILD_WAIT_S`` for its turn gets a 503 to retry. The
endpoints are plain ``def``: FastAPI runs them on its thread pool, off the event loop.
Any signed-in role may read them (observers included), like the telemetry they come from.
"""

from __future__ import annotations

import dataclasses
import json
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Depends, HTTPException, status
from fastapi.responses import Response, StreamingResponse
from sqlalchemy import select

from app.api.deps import CurrentUser, ServicesDep
from app.db.models import TrainingSession
from app.reports.context import SessionReport, build_session_report
from app.reports.pdf import render_session_pdf, render_trends_pdf
from app.reports.tables import pushes_csv, segments_csv, sidecar
from app.reports.trends import PatientTrends, patient_trends
from app.schemas.common import PathId, errors
from app.schemas.report import (
    AnalysisInfo,
    PowerThreshold,
    PushesReply,
    ReportEventOut,
    SessionFigures,
    TrendsReply,
)
from app.services.container import Services
from app.telemetry_query import csv_stream, iter_telemetry
from engine.analysis import ANALYSIS_VERSION, PushParams

router = APIRouter(tags=["reports"])
MAX_CONCURRENT_BUILDS = 2
BUILD_WAIT_S = 30.0
_builds = threading.BoundedSemaphore(MAX_CONCURRENT_BUILDS)
_DEFAULT = PushParams()


@contextmanager
def _build_slot() -> Iterator[None]:
    if not _builds.acquire(timeout=BUILD_WAIT_S):
        raise HTTPException(
            status.HTTP_503_SERVICE_UNAVAILABLE,
            f"{MAX_CONCURRENT_BUILDS} reports are being built; retry in a few seconds",
        )
    try:
        yield
    finally:
        _builds.release()


def _params(power_threshold_w: float) -> PushParams:
    """Push detection with this threshold; the onset stays at its 5 W default (the query's
    lower bound keeps the threshold at or above it)."""
    return PushParams(power_threshold_w=power_threshold_w)


def _report(services: Services, session_id: int, params: PushParams) -> SessionReport:
    with services.session_factory() as db:
        row = db.execute(
            select(TrainingSession.state, TrainingSession.samples).where(
                TrainingSession.id == session_id
            )
        ).one_or_none()
    if row is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"session {session_id} not found")
    if not row.samples:
        raise HTTPException(
            status.HTTP_409_CONFLICT,
            f"session {session_id} has no recorded telemetry yet (state {row.state})",
        )
    with _build_slot():
        try:
            return build_session_report(services.session_factory, session_id, params)
        except LookupError:
            raise HTTPException(
                status.HTTP_404_NOT_FOUND, f"session {session_id} not found"
            ) from None


def session_report(
    session_id: PathId,
    services: ServicesDep,
    _user: CurrentUser,
    power_threshold_w: PowerThreshold = _DEFAULT.power_threshold_w,
) -> SessionReport:
    """The session's report, built for this request (signed in first, then 404/409/503)."""
    return _report(services, session_id, _params(power_threshold_w))


ReportDep = Annotated[SessionReport, Depends(session_report)]


def _attachment(name: str) -> dict[str, str]:
    return {"Content-Disposition": f'attachment; filename="{name}"'}


_PDF: dict[int | str, dict[str, Any]] = {
    200: {"content": {"application/pdf": {}}, "description": "the report, A4 PDF"}
}


@router.get(
    "/api/sessions/{session_id}/report.pdf",
    response_class=Response,
    responses={**_PDF, **errors(401, 404, 409, 503)},
)
def session_report_pdf(report: ReportDep) -> Response:
    """The session's PDF report: patient, wheelchair, scenario, figures, route map, plots,
    segments, pushes, events and faults."""
    return Response(
        render_session_pdf(report),
        media_type="application/pdf",
        headers=_attachment(f"session-{report.session.id}-report.pdf"),
    )


@router.get(
    "/api/sessions/{session_id}/report.csv",
    response_class=Response,
    responses={
        200: {"content": {"text/csv": {}}, "description": "the table, units in the header"},
        **errors(401, 404, 409, 503),
    },
)
def session_report_csv(
    session_id: PathId,
    services: ServicesDep,
    _user: CurrentUser,
    table: Literal["pushes", "segments", "telemetry"] = "pushes",
    power_threshold_w: PowerThreshold = _DEFAULT.power_threshold_w,
) -> Response:
    """One table of the report as CSV: ``pushes`` (default), ``segments``, or the full-rate
    ``telemetry`` (streamed). Its metadata is ``report.json`` with the same ``table``."""
    name = f"session-{session_id}-{table}.csv"
    if table == "telemetry":
        try:
            pieces = iter_telemetry(services.session_factory, session_id)
        except LookupError:
            raise HTTPException(
                status.HTTP_404_NOT_FOUND, f"session {session_id} not found"
            ) from None
        return StreamingResponse(
            csv_stream(pieces), media_type="text/csv", headers=_attachment(name)
        )
    report = _report(services, session_id, _params(power_threshold_w))
    body = pushes_csv(report) if table == "pushes" else segments_csv(report)
    return Response(body, media_type="text/csv", headers=_attachment(name))


@router.get(
    "/api/sessions/{session_id}/report.json",
    responses={
        200: {"description": "the table's JSON sidecar: units, parameters, version, events"},
        **errors(401, 404, 409, 503),
    },
)
def session_report_sidecar(
    report: ReportDep, table: Literal["pushes", "segments", "telemetry"] = "pushes"
) -> Response:
    """The JSON sidecar of ``report.csv?table=…``: every column with its unit and meaning,
    the session, patient, wheelchair and scenario, the analysis parameters and summary,
    the software version and the named events."""
    return Response(
        json.dumps(sidecar(report, table), ensure_ascii=False, indent=1),
        media_type="application/json",
        headers=_attachment(f"session-{report.session.id}-{table}.csv.json"),
    )


@router.get(
    "/api/sessions/{session_id}/pushes",
    response_model=PushesReply,
    responses=errors(401, 404, 409, 503),
)
def session_pushes(report: ReportDep) -> PushesReply:
    """Every push of both sides in time order, the route segments and the session's
    figures (definitions and units: docs/reports.md)."""
    m = report.metrics
    return PushesReply(
        session_id=report.session.id,
        state=report.session.state,
        analysis=AnalysisInfo(
            version=m.analysis_version,
            analysis_rate_hz=m.rate_hz,
            source_rate_hz=report.source_rate_hz,
            source_samples=report.source_samples,
            push_parameters=m.push_params,
            segment_parameters=m.segment_params,
        ),
        figures=SessionFigures(
            recorded_s=m.recorded_s,
            running_s=m.running_s,
            distance_m=m.distance_m,
            mean_speed_mps=m.mean_speed_mps,
            peak_speed_mps=m.peak_speed_mps,
            fidelity_rms_pct=m.fidelity_rms_pct,
            route_time_s=report.route_time_s,
            left=m.left,
            right=m.right,
            symmetry=m.symmetry,
        ),
        segments=list(m.segments),
        segment_classes=list(m.segment_classes),
        pushes=list(m.pushes),
        goals_reached=[ReportEventOut(**dataclasses.asdict(e)) for e in report.goals_reached],
        faults=[ReportEventOut(**dataclasses.asdict(e)) for e in report.faults],
    )


def _trends(services: Services, patient_id: int) -> PatientTrends:
    with _build_slot():
        try:
            return patient_trends(services.session_factory, patient_id)
        except LookupError:
            raise HTTPException(
                status.HTTP_404_NOT_FOUND, f"patient {patient_id} not found"
            ) from None


@router.get(
    "/api/patients/{patient_id}/trends",
    response_model=TrendsReply,
    responses=errors(401, 404, 503),
)
def patient_trends_json(
    patient_id: PathId, services: ServicesDep, _user: CurrentUser
) -> TrendsReply:
    """The patient's sessions that ran, oldest first: push frequency, peak force, speed,
    symmetry and time per route, as points and as series."""
    trends = _trends(services, patient_id)
    doc = trends.to_dict()
    return TrendsReply(
        patient_id=trends.patient.id,
        identifier=trends.patient.identifier,
        full_name=trends.patient.full_name,
        analysis_version=ANALYSIS_VERSION,
        points=list(trends.points),
        metrics=doc["metrics"],
    )


@router.get(
    "/api/patients/{patient_id}/trends.pdf",
    response_class=Response,
    responses={**_PDF, **errors(401, 404, 503)},
)
def patient_trends_pdf(patient_id: PathId, services: ServicesDep, _user: CurrentUser) -> Response:
    """The trends as one PDF page: a table of the sessions and their figures over time."""
    trends = _trends(services, patient_id)
    return Response(
        render_trends_pdf(trends),
        media_type="application/pdf",
        headers=_attachment(f"patient-{patient_id}-trends.pdf"),
    )
