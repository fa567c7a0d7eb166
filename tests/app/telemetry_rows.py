"""Shared by the telemetry tests: a fake ring, hand-checkable rows, a session in a temp DB.

A row for ``seq`` k is at engine time ``T0_S + k/1000`` s; its 19 physical fields are
``k + i/4`` for the i-th of them (1…19), exact in float32, so every value is easy to
write down by hand; state and fault are given.
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Iterable
from pathlib import Path

from sqlalchemy.orm import Session, sessionmaker

from app.db.engine import make_engine, make_session_factory
from app.db.models import Base, Patient, Scenario, TrainingSession
from engine.codes import TELEMETRY_FIELDS

T0_S = 100.0
RUNNING = 3


def row(seq: int, state: int = RUNNING, fault: int = 0) -> tuple[float, ...]:
    values: list[float] = [float(seq), T0_S + seq / 1000]
    physical = iter(range(1, 20))
    for name in TELEMETRY_FIELDS[1:]:
        if name == "state":
            values.append(float(state))
        elif name == "fault":
            values.append(float(fault))
        else:
            values.append(seq + next(physical) / 4)
    return tuple(values)


class FakeRing:
    """Hands out queued rows once, as :meth:`Channel.drain_telemetry` would."""

    def __init__(self) -> None:
        self.lost_samples = 0
        self.queued: list[tuple[float, ...]] = []

    def feed(self, seqs: Iterable[int], state: int = RUNNING, fault: int = 0) -> None:
        self.queued.extend(row(s, state, fault) for s in seqs)

    def drain_telemetry(self) -> list[tuple[float, ...]]:
        out, self.queued = self.queued, []
        return out


def make_db(tmp_path: Path) -> sessionmaker[Session]:
    engine = make_engine(f"sqlite:///{tmp_path / 'telemetry.db'}")
    Base.metadata.create_all(engine)
    return make_session_factory(engine)


def add_session(factory: sessionmaker[Session], state: str = "running") -> int:
    with factory() as db:
        patient = db.query(Patient).first()
        if patient is None:
            patient = Patient(identifier="P1", full_name="Pat Ient", body_mass_kg=70.0)
            db.add(patient)
        scenario = db.query(Scenario).first()
        if scenario is None:
            scenario = Scenario(name="flat", document={})
            db.add(scenario)
        db.flush()
        session = TrainingSession(
            patient_id=patient.id,
            scenario_id=scenario.id,
            scheduled_at=dt.datetime.now(dt.UTC),
            state=state,
        )
        db.add(session)
        db.commit()
        return session.id
