"""The Quick start's demo: a clinician with a one-time password, a demo patient with a
wheelchair, and a session with a virtual rider that starts as soon as the app is up, so a
newcomer sees the rig move at once. Nothing here runs unless ``--demo`` is given."""

from __future__ import annotations

import datetime as dt

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.db.models import Patient, Scenario, TrainingSession, User, Wheelchair
from app.security.passwords import generate_password, hash_password

DEMO_USER = "demo"
DEMO_PATIENT = "DEMO-0001"


def ensure_demo_clinician(db: Session) -> str:
    """Create (or re-key) the demo clinician; returns its new one-time password."""
    password = generate_password()
    user = db.scalar(select(User).where(User.username == DEMO_USER))
    if user is None:
        user = User(username=DEMO_USER, display_name="Demo Clinician", role="clinician")
        db.add(user)
    user.password_hash = hash_password(password)
    user.active = True
    db.commit()
    return password


def ensure_demo_session(db: Session, duration_s: float = 600.0) -> int:
    """A scheduled virtual-rider session on the mixed course for the demo patient."""
    patient = db.scalar(select(Patient).where(Patient.identifier == DEMO_PATIENT))
    if patient is None:
        patient = Patient(
            identifier=DEMO_PATIENT,
            full_name="Demo Patient",
            body_mass_kg=75.0,
            notes="Created by `wheelsim serve --demo`; a virtual rider pushes for them.",
        )
        patient.wheelchairs = [
            Wheelchair(
                name="Demo rigid-frame chair",
                chair_mass_kg=13.0,
                wheel_radius_m=0.305,
                rim_radius_m=0.27,
                track_width_m=0.56,
                com_offset_m=0.12,
            )
        ]
        db.add(patient)
        db.flush()
    scenario = db.scalar(select(Scenario).where(Scenario.name == "mixed_course"))
    if scenario is None:
        raise RuntimeError("the built-in scenario mixed_course is missing")
    user = db.scalar(select(User).where(User.username == DEMO_USER))
    row = TrainingSession(
        patient_id=patient.id,
        wheelchair_id=patient.wheelchairs[0].id if patient.wheelchairs else None,
        scenario_id=scenario.id,
        scheduled_at=dt.datetime.now(dt.UTC),
        planned_duration_s=duration_s,
        rider="laps",
        notes="demo session (virtual rider)",
        created_by_id=user.id if user is not None else None,
    )
    db.add(row)
    db.commit()
    return row.id
