"""Rig-wide controls: the e-stop and clearing a latched fault."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, Request
from pydantic import BaseModel, Field, StrictFloat

from app.api.deps import CurrentUser, DbDep, ServicesDep, StaffWriter
from app.schemas.common import errors
from app.schemas.session import ControlResult
from app.services.session_control import ControlError, SessionController
from engine.live.loop import HAND_COMMAND_MAX_NM, HAND_COMMAND_MAX_S

router = APIRouter(prefix="/api", tags=["control"], responses=errors(401, 409, 503))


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


@router.post("/faults/clear", response_model=ControlResult, responses=errors(403))
async def clear_fault(
    db: DbDep, user: StaffWriter, services: ServicesDep, request: Request
) -> ControlResult:
    """Clear a latched fault or e-stop (refused, with the reason, while its cause persists)."""
    try:
        state = await _ctl(services).clear_fault(db, user, request)
    except ControlError as exc:
        raise HTTPException(exc.status, exc.message) from None
    return ControlResult(engine_state=state, message="fault cleared")


class HandPush(BaseModel):
    """Simulated hands on the rims (sim rig only): the keyboard's push and brake."""

    left_nm: StrictFloat = Field(ge=-HAND_COMMAND_MAX_NM, le=HAND_COMMAND_MAX_NM, examples=[15.0])
    right_nm: StrictFloat = Field(ge=-HAND_COMMAND_MAX_NM, le=HAND_COMMAND_MAX_NM, examples=[15.0])
    hold_s: StrictFloat = Field(
        0.2,
        gt=0.0,
        le=HAND_COMMAND_MAX_S,
        description="how long the torque holds; a lost key-up cannot keep a wheel pushed",
    )


@router.post("/rig/hand", response_model=ControlResult, responses=errors(400, 403))
async def hand_push(body: HandPush, user: StaffWriter, services: ServicesDep) -> ControlResult:
    """Push (positive) or brake (negative torque against the motion) the simulated rig's
    hand rims for up to half a second. Refused on a real rig (a patient is on it)."""
    engine = services.engine
    if engine is None or not engine.alive:
        raise HTTPException(503, "the engine is not running")
    if services.settings.rig != "sim":
        raise HTTPException(409, "hand pushes drive the simulated rig only")
    outcome = await engine.command("hand", (body.left_nm, body.right_nm, body.hold_s))
    if not outcome.accepted:
        raise HTTPException(409, outcome.reason)
    return ControlResult(engine_state=outcome.state, message="ok")
