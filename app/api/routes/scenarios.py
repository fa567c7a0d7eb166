"""Scenarios: the built-in library (read-only) and clinician-authored routes."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, HTTPException, Request, Response, status
from sqlalchemy import func, select

from app.api.deps import CurrentUser, DbDep, StaffWriter
from app.db.models import Scenario, TrainingSession
from app.schemas.common import PathId, errors
from app.schemas.scenario import ScenarioCreate, ScenarioDetail, ScenarioPublic, ScenarioUpdate
from app.services.audit import audit
from app.services.scenarios import ScenarioRejected, build_document, public_view

router = APIRouter(prefix="/api/scenarios", tags=["scenarios"], responses=errors(401))


def _row(db: DbDep, scenario_id: int) -> Scenario:
    row = db.get(Scenario, scenario_id)
    if row is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"scenario {scenario_id} not found")
    return row


def _rejected(exc: ScenarioRejected) -> HTTPException:
    """The same shape as FastAPI's own validation errors, so a form shows it by the field."""
    loc = ["body", *exc.field.split(".")]
    return HTTPException(
        status.HTTP_422_UNPROCESSABLE_CONTENT,
        [{"loc": loc, "msg": str(exc), "type": "scenario_invalid"}],
    )


@router.get("", response_model=list[ScenarioPublic])
def list_scenarios(db: DbDep, _user: CurrentUser) -> list[dict[str, Any]]:
    rows = db.scalars(select(Scenario).order_by(Scenario.builtin.desc(), Scenario.name))
    return [public_view(r) for r in rows]


@router.post(
    "",
    response_model=ScenarioDetail,
    status_code=status.HTTP_201_CREATED,
    responses=errors(400, 403, 409),
)
def create_scenario(
    body: ScenarioCreate, db: DbDep, user: StaffWriter, request: Request
) -> dict[str, Any]:
    if db.scalar(select(Scenario).where(Scenario.name == body.name)) is not None:
        raise HTTPException(status.HTTP_409_CONFLICT, f"scenario {body.name!r} already exists")
    try:
        built = build_document(body.document, body.name)
    except ScenarioRejected as exc:
        raise _rejected(exc) from None
    row = Scenario(
        name=body.name,
        title=built.title,
        description=built.description,
        builtin=False,
        document=built.source,
        created_by_id=user.id,
    )
    db.add(row)
    db.flush()
    audit(db, user, "scenario.create", "scenario", row.id, {"name": row.name}, request)
    db.commit()
    return public_view(row, detail=True)


@router.get("/{scenario_id}", response_model=ScenarioDetail, responses=errors(404))
def read_scenario(scenario_id: PathId, db: DbDep, _user: CurrentUser) -> dict[str, Any]:
    return public_view(_row(db, scenario_id), detail=True)


@router.put("/{scenario_id}", response_model=ScenarioDetail, responses=errors(400, 403, 404, 409))
def replace_scenario(
    scenario_id: PathId, body: ScenarioUpdate, db: DbDep, user: StaffWriter, request: Request
) -> dict[str, Any]:
    row = _row(db, scenario_id)
    if row.builtin:
        raise HTTPException(status.HTTP_409_CONFLICT, "built-in scenarios are read-only")
    try:
        built = build_document(body.document, row.name)
    except ScenarioRejected as exc:
        raise _rejected(exc) from None
    row.document, row.title, row.description = built.source, built.title, built.description
    audit(db, user, "scenario.update", "scenario", row.id, {"name": row.name}, request)
    db.commit()
    return public_view(row, detail=True)


@router.delete(
    "/{scenario_id}", status_code=status.HTTP_204_NO_CONTENT, responses=errors(403, 404, 409)
)
def delete_scenario(
    scenario_id: PathId, db: DbDep, user: StaffWriter, request: Request
) -> Response:
    row = _row(db, scenario_id)
    if row.builtin:
        raise HTTPException(status.HTTP_409_CONFLICT, "built-in scenarios are read-only")
    used = db.scalar(
        select(func.count())
        .select_from(TrainingSession)
        .where(TrainingSession.scenario_id == scenario_id)
    )
    if used:
        raise HTTPException(
            status.HTTP_409_CONFLICT, f"scenario {scenario_id} is used by {used} session(s)"
        )
    audit(db, user, "scenario.delete", "scenario", row.id, {"name": row.name}, request)
    db.delete(row)
    db.commit()
    return Response(status_code=status.HTTP_204_NO_CONTENT)
