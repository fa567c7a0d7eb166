"""Sessions: scheduling (CRUD), control (start, pause, resume, stop) and events."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, HTTPException, Query, Request, Response, status
from sqlalchemy import select

from app.api.deps import CurrentUser, DbDep, ServicesDep, StaffWriter
from app.db.models import Patient, Scenario, SessionEvent, TrainingSession, Wheelchair
from app.schemas.common import MAX_ID, IsoDatetime, PathId, errors
from app.schemas.session import (
    ControlResult,
    EventPublic,
    SessionCreate,
    SessionPublic,
    SessionState,
    SessionUpdate,
    StopRequest,
)
from app.services.audit import audit
from app.services.session_control import ControlError, SessionController

router = APIRouter(prefix="/api/sessions", tags=["sessions"], responses=errors(401))

CONTROL_ERRORS = errors(403, 404, 409, 503)


def _session(db: DbDep, session_id: int) -> TrainingSession:
    row = db.get(TrainingSession, session_id)
    if row is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"session {session_id} not found")
    return row


def _check_refs(
    db: DbDep, patient_id: int, scenario_id: int | None, wheelchair_id: int | None
) -> None:
    if db.get(Patient, patient_id) is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"patient {patient_id} not found")
    if scenario_id is not None and db.get(Scenario, scenario_id) is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"scenario {scenario_id} not found")
    if wheelchair_id is not None:
        chair = db.get(Wheelchair, wheelchair_id)
        if chair is None or chair.patient_id != patient_id:
            raise HTTPException(
                status.HTTP_404_NOT_FOUND,
                f"wheelchair {wheelchair_id} of patient {patient_id} not found",
            )


@router.get("", response_model=list[SessionPublic])
def list_sessions(
    db: DbDep,
    _user: CurrentUser,
    patient_id: Annotated[int | None, Query(ge=1, le=MAX_ID)] = None,
    state: SessionState | None = None,
    scheduled_from: Annotated[IsoDatetime | None, Query(description="inclusive")] = None,
    scheduled_to: Annotated[IsoDatetime | None, Query(description="exclusive")] = None,
    limit: Annotated[int, Query(ge=1, le=1000)] = 200,
    offset: Annotated[int, Query(ge=0, le=MAX_ID)] = 0,
) -> list[TrainingSession]:
    stmt = select(TrainingSession).order_by(TrainingSession.scheduled_at, TrainingSession.id)
    if patient_id is not None:
        stmt = stmt.where(TrainingSession.patient_id == patient_id)
    if state is not None:
        stmt = stmt.where(TrainingSession.state == state)
    if scheduled_from is not None:
        stmt = stmt.where(TrainingSession.scheduled_at >= scheduled_from)
    if scheduled_to is not None:
        stmt = stmt.where(TrainingSession.scheduled_at < scheduled_to)
    return list(db.scalars(stmt.limit(limit).offset(offset)))


@router.post(
    "",
    response_model=SessionPublic,
    status_code=status.HTTP_201_CREATED,
    responses=errors(400, 403, 404),
)
def create_session(
    body: SessionCreate, db: DbDep, user: StaffWriter, request: Request
) -> TrainingSession:
    _check_refs(db, body.patient_id, body.scenario_id, body.wheelchair_id)
    row = TrainingSession(**body.model_dump(), created_by_id=user.id)
    db.add(row)
    db.flush()
    audit(db, user, "session.create", "session", row.id, {"patient": body.patient_id}, request)
    db.commit()
    return row


@router.get("/{session_id}", response_model=SessionPublic, responses=errors(404))
def read_session(session_id: PathId, db: DbDep, _user: CurrentUser) -> TrainingSession:
    return _session(db, session_id)


@router.patch("/{session_id}", response_model=SessionPublic, responses=errors(400, 403, 404, 409))
def update_session(
    session_id: PathId, body: SessionUpdate, db: DbDep, user: StaffWriter, request: Request
) -> TrainingSession:
    row = _session(db, session_id)
    changes = body.model_dump(exclude_unset=True)
    if row.state != "scheduled" and set(changes) - {"notes"}:
        raise HTTPException(
            status.HTTP_409_CONFLICT, f"session {session_id} is {row.state}: only notes may change"
        )
    _check_refs(
        db,
        row.patient_id,
        changes.get("scenario_id"),
        changes.get("wheelchair_id"),
    )
    for key, value in changes.items():
        setattr(row, key, value)
    audit(db, user, "session.update", "session", row.id, {"fields": sorted(changes)}, request)
    db.commit()
    return row


@router.delete(
    "/{session_id}", status_code=status.HTTP_204_NO_CONTENT, responses=errors(403, 404, 409)
)
def delete_session(session_id: PathId, db: DbDep, user: StaffWriter, request: Request) -> Response:
    row = _session(db, session_id)
    if row.state in ("running", "paused"):
        raise HTTPException(status.HTTP_409_CONFLICT, f"session {session_id} is {row.state}")
    audit(db, user, "session.delete", "session", row.id, {"state": row.state}, request)
    db.delete(row)
    db.commit()
    return Response(status_code=status.HTTP_204_NO_CONTENT)


@router.get("/{session_id}/events", response_model=list[EventPublic], responses=errors(404))
def session_events(
    session_id: PathId,
    db: DbDep,
    _user: CurrentUser,
    kind: Annotated[str | None, Query(max_length=32)] = None,
    limit: Annotated[int, Query(ge=1, le=10000)] = 1000,
    offset: Annotated[int, Query(ge=0, le=MAX_ID)] = 0,
) -> list[SessionEvent]:
    _session(db, session_id)
    stmt = select(SessionEvent).where(SessionEvent.session_id == session_id)
    if kind is not None:
        stmt = stmt.where(SessionEvent.kind == kind)
    stmt = stmt.order_by(SessionEvent.id).limit(limit).offset(offset)
    return list(db.scalars(stmt))


# -- control ------------------------------------------------------------------------------
def controller(services: ServicesDep) -> SessionController:
    ctl: SessionController = services.extras["controller"]
    return ctl


async def _control(
    action: str,
    session_id: int,
    db: DbDep,
    user: StaffWriter,
    services: ServicesDep,
    request: Request,
    outcome: str = "completed",
) -> ControlResult:
    row = _session(db, session_id)
    ctl = controller(services)
    try:
        if action == "start":
            state = await ctl.start(db, row, user, request)
        elif action == "pause":
            state = await ctl.pause(db, row, user, request)
        elif action == "resume":
            state = await ctl.resume(db, row, user, request)
        else:
            state = await ctl.stop(db, row, user, request, outcome)
    except ControlError as exc:
        raise HTTPException(exc.status, exc.message) from None
    db.refresh(row)
    return ControlResult(
        session=SessionPublic.model_validate(row), engine_state=state, message=f"{action}: ok"
    )


@router.post("/{session_id}/start", response_model=ControlResult, responses=CONTROL_ERRORS)
async def start_session(
    session_id: PathId, db: DbDep, user: StaffWriter, services: ServicesDep, request: Request
) -> ControlResult:
    """Load the session into the engine and arm it: the rig homes and calibrates the
    rollers (a few seconds), then the run starts by itself. 409 if another session runs."""
    return await _control("start", session_id, db, user, services, request)


@router.post("/{session_id}/pause", response_model=ControlResult, responses=CONTROL_ERRORS)
async def pause_session(
    session_id: PathId, db: DbDep, user: StaffWriter, services: ServicesDep, request: Request
) -> ControlResult:
    return await _control("pause", session_id, db, user, services, request)


@router.post("/{session_id}/resume", response_model=ControlResult, responses=CONTROL_ERRORS)
async def resume_session(
    session_id: PathId, db: DbDep, user: StaffWriter, services: ServicesDep, request: Request
) -> ControlResult:
    """From paused; or, after a cleared fault, re-arm (re-calibrate) and run on."""
    return await _control("resume", session_id, db, user, services, request)


@router.post(
    "/{session_id}/stop", response_model=ControlResult, responses={**errors(400), **CONTROL_ERRORS}
)
async def stop_session(
    session_id: PathId,
    db: DbDep,
    user: StaffWriter,
    services: ServicesDep,
    request: Request,
    body: StopRequest | None = None,
) -> ControlResult:
    """End the session: completed, or aborted (asked for, or the rig is in a fault)."""
    outcome = body.outcome if body is not None else "completed"
    return await _control("stop", session_id, db, user, services, request, outcome)
