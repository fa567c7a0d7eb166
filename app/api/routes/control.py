"""Rig-wide controls: the e-stop and clearing a latched fault."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, Request

from app.api.deps import CurrentUser, DbDep, ServicesDep, StaffWriter
from app.schemas.session import ControlResult
from app.services.session_control import ControlError, SessionController

router = APIRouter(prefix="/api", tags=["control"])


def _ctl(services: ServicesDep) -> SessionController:
    ctl: SessionController = services.extras["controller"]
    return ctl


@router.post("/estop", response_model=ControlResult)
async def estop(
    db: DbDep, user: CurrentUser, services: ServicesDep, request: Request
) -> ControlResult:
    """E-stop: motors to their safe state within a tick, whatever the session is doing.
    The fault latches; only ``POST /api/faults/clear`` by a clinician leaves it.

    Any signed-in user may press it, observers too: stopping never moves the rig, and
    whoever watches a patient in trouble must be able to stop it (deliberate; the other
    control routes need a clinician)."""
    try:
        state = await _ctl(services).estop(db, user, request)
    except ControlError as exc:
        raise HTTPException(exc.status, exc.message) from None
    return ControlResult(engine_state=state, message="e-stop engaged")


@router.post("/faults/clear", response_model=ControlResult)
async def clear_fault(
    db: DbDep, user: StaffWriter, services: ServicesDep, request: Request
) -> ControlResult:
    """Clear a latched fault or e-stop (refused, with the reason, while its cause persists)."""
    try:
        state = await _ctl(services).clear_fault(db, user, request)
    except ControlError as exc:
        raise HTTPException(exc.status, exc.message) from None
    return ControlResult(engine_state=state, message="fault cleared")
