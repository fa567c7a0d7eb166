"""Rig-wide controls: the e-stop and clearing a latched fault."""

from __future__ import annotations

import hmac
from typing import Annotated

from fastapi import APIRouter, Depends, HTTPException, Request, status
from pydantic import BaseModel, Field, StrictFloat
from sqlalchemy import select

from app.api.deps import DbDep, ServicesDep, StaffWriter
from app.db.models import LoginSession, User, utcnow
from app.schemas.common import errors
from app.schemas.session import ControlResult
from app.security.auth import SESSION_COOKIE, resolve_principal, token_sha256
from app.services.session_control import ControlError, SessionController
from engine.codes import HAND_COMMAND_MAX_NM, HAND_COMMAND_MAX_S

router = APIRouter(prefix="/api", tags=["control"], responses=errors(401, 409, 503))
ESTOP_GRACE_S = 12 * 3600.0
"""A login signed off for inactivity still works the E-STOP this long (same browser, its
CSRF token): a screen left idle beside the rig must stop it without a new sign-in. A login
ended on purpose (sign-out, an admin) has no grace: its browser dropped the cookie, so only
a copy of it could still press, and the sign-out wiped the CSRF token that would match."""


def estop_user(request: Request, db: DbDep) -> User:
    """Who presses E-STOP: any signed-in user, or the user of a login the idle logoff
    ended in the last ``ESTOP_GRACE_S`` (cookie and its X-CSRF-Token, so no other site can
    press it), else 401. Stopping never moves the rig; it only ever errs on the safe side."""
    principal = resolve_principal(request, db)
    if principal is not None:
        return principal.user
    token = request.cookies.get(SESSION_COOKIE)
    if token:
        login = db.scalar(
            select(LoginSession).where(LoginSession.token_sha256 == token_sha256(token))
        )
        csrf = request.headers.get("x-csrf-token", "")
        if (
            login is not None
            and login.user.active
            and csrf
            and hmac.compare_digest(csrf, login.csrf_token)
            and (utcnow() - login.last_seen_at).total_seconds() <= ESTOP_GRACE_S
        ):
            return login.user
    raise HTTPException(status.HTTP_401_UNAUTHORIZED, "not signed in")


EStopUser = Annotated[User, Depends(estop_user)]


def _ctl(services: ServicesDep) -> SessionController:
    ctl: SessionController = services.extras["controller"]
    return ctl


@router.post("/estop", response_model=ControlResult)
async def estop(
    db: DbDep, user: EStopUser, services: ServicesDep, request: Request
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
