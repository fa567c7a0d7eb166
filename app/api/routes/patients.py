"""Patients and their wheelchair profiles."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, HTTPException, Query, Request, Response, status
from sqlalchemy import func, or_, select
from sqlalchemy.exc import IntegrityError

from app.api.deps import CurrentUser, DbDep, StaffWriter
from app.db.models import Patient, TrainingSession, Wheelchair
from app.schemas.common import MAX_ID, PathId, errors
from app.schemas.patient import (
    PatientCreate,
    PatientPublic,
    PatientUpdate,
    WheelchairCreate,
    WheelchairPublic,
    WheelchairUpdate,
)
from app.services.audit import audit

router = APIRouter(prefix="/api/patients", tags=["patients"], responses=errors(401))


def _patient(db: DbDep, patient_id: int) -> Patient:
    row = db.get(Patient, patient_id)
    if row is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"patient {patient_id} not found")
    return row


def _commit_unique(db: DbDep, what: str) -> None:
    try:
        db.commit()
    except IntegrityError:
        db.rollback()
        raise HTTPException(status.HTTP_409_CONFLICT, f"{what} already exists") from None


@router.get("", response_model=list[PatientPublic])
def list_patients(
    db: DbDep,
    _user: CurrentUser,
    q: Annotated[
        str | None,
        # No control characters: SQLite ends a LIKE pattern at NUL (matching everyone),
        # PostgreSQL refuses one.
        Query(max_length=200, pattern=r"^[^\x00-\x1f\x7f]*$", description="name or identifier"),
    ] = None,
    limit: Annotated[int, Query(ge=1, le=500)] = 100,
    offset: Annotated[int, Query(ge=0, le=MAX_ID)] = 0,
) -> list[Patient]:
    stmt = select(Patient).order_by(Patient.full_name, Patient.id)
    if q:
        text = q.lower()
        # autoescape: % and _ in the query are the characters themselves, not wildcards.
        stmt = stmt.where(
            or_(
                func.lower(Patient.full_name).contains(text, autoescape=True),
                func.lower(Patient.identifier).contains(text, autoescape=True),
            )
        )
    return list(db.scalars(stmt.limit(limit).offset(offset)))


@router.post(
    "",
    response_model=PatientPublic,
    status_code=status.HTTP_201_CREATED,
    responses=errors(400, 403, 409),
)
def create_patient(body: PatientCreate, db: DbDep, user: StaffWriter, request: Request) -> Patient:
    row = Patient(**body.model_dump(exclude={"wheelchairs"}))
    row.wheelchairs = [Wheelchair(**w.model_dump()) for w in body.wheelchairs]
    db.add(row)
    try:
        db.flush()
    except IntegrityError:
        db.rollback()
        raise HTTPException(
            status.HTTP_409_CONFLICT, f"identifier {body.identifier!r} already exists"
        ) from None
    audit(db, user, "patient.create", "patient", row.id, {"identifier": row.identifier}, request)
    db.commit()
    return row


@router.get("/{patient_id}", response_model=PatientPublic, responses=errors(404))
def read_patient(patient_id: PathId, db: DbDep, _user: CurrentUser) -> Patient:
    return _patient(db, patient_id)


@router.patch("/{patient_id}", response_model=PatientPublic, responses=errors(400, 403, 404, 409))
def update_patient(
    patient_id: PathId, body: PatientUpdate, db: DbDep, user: StaffWriter, request: Request
) -> Patient:
    row = _patient(db, patient_id)
    changes = body.model_dump(exclude_unset=True)  # null only where the schema allows it
    for key, value in changes.items():
        setattr(row, key, value)
    audit(db, user, "patient.update", "patient", row.id, {"fields": sorted(changes)}, request)
    _commit_unique(db, f"identifier {row.identifier!r}")
    return row


@router.delete(
    "/{patient_id}", status_code=status.HTTP_204_NO_CONTENT, responses=errors(403, 404, 409)
)
def delete_patient(patient_id: PathId, db: DbDep, user: StaffWriter, request: Request) -> Response:
    row = _patient(db, patient_id)
    sessions = db.scalar(
        select(func.count())
        .select_from(TrainingSession)
        .where(TrainingSession.patient_id == patient_id)
    )
    if sessions:
        raise HTTPException(
            status.HTTP_409_CONFLICT,
            f"patient {patient_id} has {sessions} session(s): their records are kept",
        )
    audit(db, user, "patient.delete", "patient", row.id, {"identifier": row.identifier}, request)
    db.delete(row)
    db.commit()
    return Response(status_code=status.HTTP_204_NO_CONTENT)


# -- wheelchairs --------------------------------------------------------------------------
def _chair(db: DbDep, patient_id: int, chair_id: int) -> Wheelchair:
    row = db.get(Wheelchair, chair_id)
    if row is None or row.patient_id != patient_id:
        raise HTTPException(
            status.HTTP_404_NOT_FOUND, f"wheelchair {chair_id} of patient {patient_id} not found"
        )
    return row


@router.get(
    "/{patient_id}/wheelchairs", response_model=list[WheelchairPublic], responses=errors(404)
)
def list_wheelchairs(patient_id: PathId, db: DbDep, _user: CurrentUser) -> list[Wheelchair]:
    return list(_patient(db, patient_id).wheelchairs)


@router.post(
    "/{patient_id}/wheelchairs",
    response_model=WheelchairPublic,
    status_code=status.HTTP_201_CREATED,
    responses=errors(400, 403, 404),
)
def create_wheelchair(
    patient_id: PathId, body: WheelchairCreate, db: DbDep, user: StaffWriter, request: Request
) -> Wheelchair:
    _patient(db, patient_id)
    row = Wheelchair(patient_id=patient_id, **body.model_dump())
    db.add(row)
    db.flush()
    audit(db, user, "wheelchair.create", "wheelchair", row.id, {"patient": patient_id}, request)
    db.commit()
    return row


@router.patch(
    "/{patient_id}/wheelchairs/{chair_id}",
    response_model=WheelchairPublic,
    responses=errors(400, 403, 404),
)
def update_wheelchair(
    patient_id: PathId,
    chair_id: PathId,
    body: WheelchairUpdate,
    db: DbDep,
    user: StaffWriter,
    request: Request,
) -> Wheelchair:
    row = _chair(db, patient_id, chair_id)
    changes = body.model_dump(exclude_unset=True)  # null only where the schema allows it
    for key, value in changes.items():
        setattr(row, key, value)
    audit(db, user, "wheelchair.update", "wheelchair", row.id, {"fields": sorted(changes)}, request)
    db.commit()
    return row


@router.delete(
    "/{patient_id}/wheelchairs/{chair_id}",
    status_code=status.HTTP_204_NO_CONTENT,
    responses=errors(403, 404),
)
def delete_wheelchair(
    patient_id: PathId, chair_id: PathId, db: DbDep, user: StaffWriter, request: Request
) -> Response:
    row = _chair(db, patient_id, chair_id)
    audit(db, user, "wheelchair.delete", "wheelchair", row.id, {"patient": patient_id}, request)
    db.delete(row)
    db.commit()
    return Response(status_code=status.HTTP_204_NO_CONTENT)
