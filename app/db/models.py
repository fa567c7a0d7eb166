"""The clinic's tables (SQLAlchemy 2, typed ``Mapped`` columns).

Alembic (``migrations/``) owns the schema; a test checks that upgrading an empty database
to head yields exactly these models. Times are UTC ``datetime``s; physical quantities are
SI with the unit in the column name. Telemetry is stored in chunks (one row per recorder
flush, the samples packed by :mod:`app.telemetry_codec`): a row per 1 kHz sample would
cost ~10× the space and insert time.
"""

from __future__ import annotations

import datetime as dt
from typing import Any, ClassVar

from sqlalchemy import (
    JSON,
    Boolean,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    LargeBinary,
    MetaData,
    String,
    Text,
    UniqueConstraint,
)
from sqlalchemy.engine import Dialect
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship
from sqlalchemy.types import TypeDecorator

ROLES = ("admin", "clinician", "observer")
SESSION_STATES = ("scheduled", "running", "paused", "completed", "aborted", "interrupted")
MODES = ("admittance", "paper")
CONTROLLERS = ("lqr", "pid")


def utcnow() -> dt.datetime:
    return dt.datetime.now(dt.UTC)


class UTCDateTime(TypeDecorator[dt.datetime]):
    """Aware UTC datetimes in and out (SQLite keeps no zone: it would hand back naive ones)."""

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: dt.datetime | None, dialect: Dialect) -> dt.datetime | None:
        if value is None:
            return None
        if value.tzinfo is None:
            raise ValueError("naive datetime: store UTC-aware times only")
        return value.astimezone(dt.UTC)

    def process_result_value(
        self, value: dt.datetime | None, dialect: Dialect
    ) -> dt.datetime | None:
        if value is None:
            return None
        return value.replace(tzinfo=dt.UTC) if value.tzinfo is None else value.astimezone(dt.UTC)


NAMING_CONVENTION = {
    "ix": "ix_%(column_0_label)s",
    "uq": "uq_%(table_name)s_%(column_0_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}
"""Named constraints: a later migration can drop or alter one (SQLite's batch mode needs
the name)."""


class Base(DeclarativeBase):
    metadata = MetaData(naming_convention=NAMING_CONVENTION)
    type_annotation_map: ClassVar[dict[Any, Any]] = {
        dt.datetime: UTCDateTime(),
        dict[str, Any]: JSON,
    }


class User(Base):
    """A clinician account (roles: admin, clinician, observer)."""

    __tablename__ = "users"
    id: Mapped[int] = mapped_column(primary_key=True)
    username: Mapped[str] = mapped_column(String(64), unique=True)
    display_name: Mapped[str] = mapped_column(String(128), default="")
    role: Mapped[str] = mapped_column(String(16))
    password_hash: Mapped[str] = mapped_column(String(256))
    active: Mapped[bool] = mapped_column(Boolean, default=True)
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)


class LoginSession(Base):
    """A browser login: the cookie holds the token, the table only its SHA-256."""

    __tablename__ = "login_sessions"
    id: Mapped[int] = mapped_column(primary_key=True)
    token_sha256: Mapped[str] = mapped_column(String(64), unique=True)
    csrf_token: Mapped[str] = mapped_column(String(64))
    user_id: Mapped[int] = mapped_column(ForeignKey("users.id", ondelete="CASCADE"), index=True)
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    last_seen_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    ended_at: Mapped[dt.datetime | None] = mapped_column(default=None)
    user: Mapped[User] = relationship(lazy="joined")  # every request needs it


class ApiToken(Base):
    """A bearer token for scripts (scheduling tools); shown once, stored as SHA-256."""

    __tablename__ = "api_tokens"
    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(128))
    token_sha256: Mapped[str] = mapped_column(String(64), unique=True)
    user_id: Mapped[int] = mapped_column(ForeignKey("users.id", ondelete="CASCADE"), index=True)
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    last_used_at: Mapped[dt.datetime | None] = mapped_column(default=None)
    revoked: Mapped[bool] = mapped_column(Boolean, default=False)
    user: Mapped[User] = relationship(lazy="joined")  # every request needs it


class Patient(Base):
    __tablename__ = "patients"
    id: Mapped[int] = mapped_column(primary_key=True)
    identifier: Mapped[str] = mapped_column(String(64), unique=True)
    """The clinic's own patient number (MRN)."""
    full_name: Mapped[str] = mapped_column(String(200))
    birth_date: Mapped[dt.date | None] = mapped_column(default=None)
    body_mass_kg: Mapped[float] = mapped_column(Float)
    notes: Mapped[str] = mapped_column(Text, default="")
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    updated_at: Mapped[dt.datetime] = mapped_column(default=utcnow, onupdate=utcnow)
    wheelchairs: Mapped[list[Wheelchair]] = relationship(
        back_populates="patient",
        cascade="all, delete-orphan",
        order_by="Wheelchair.id",
        lazy="selectin",  # a patient list is two queries, not one per patient
    )


class Wheelchair(Base):
    """One of a patient's wheelchairs, as the engine needs it (SI units)."""

    __tablename__ = "wheelchairs"
    id: Mapped[int] = mapped_column(primary_key=True)
    patient_id: Mapped[int] = mapped_column(
        ForeignKey("patients.id", ondelete="CASCADE"), index=True
    )
    name: Mapped[str] = mapped_column(String(128))
    chair_mass_kg: Mapped[float] = mapped_column(Float)
    wheel_radius_m: Mapped[float] = mapped_column(Float)
    rim_radius_m: Mapped[float] = mapped_column(Float)
    track_width_m: Mapped[float] = mapped_column(Float)
    com_offset_m: Mapped[float] = mapped_column(Float)
    yaw_inertia_kgm2: Mapped[float | None] = mapped_column(Float, default=None)
    """None: estimated from the total mass when a session starts."""
    notes: Mapped[str] = mapped_column(Text, default="")
    patient: Mapped[Patient] = relationship(back_populates="wheelchairs")


class Scenario(Base):
    """A route: built-in (synced from the engine's library, read-only) or authored."""

    __tablename__ = "scenarios"
    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(64), unique=True)
    title: Mapped[str] = mapped_column(String(200), default="")
    description: Mapped[str] = mapped_column(Text, default="")
    builtin: Mapped[bool] = mapped_column(Boolean, default=False)
    document: Mapped[dict[str, Any]] = mapped_column(JSON)
    """The scenario file (docs/scenario-format.md), as validated on upload."""
    created_by_id: Mapped[int | None] = mapped_column(
        ForeignKey("users.id", ondelete="SET NULL"), default=None
    )
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    updated_at: Mapped[dt.datetime] = mapped_column(default=utcnow, onupdate=utcnow)


class TrainingSession(Base):
    """A session on the rig: scheduled, then run once (``sessions`` in the API)."""

    __tablename__ = "sessions"
    id: Mapped[int] = mapped_column(primary_key=True)
    patient_id: Mapped[int] = mapped_column(
        ForeignKey("patients.id", ondelete="RESTRICT"), index=True
    )
    wheelchair_id: Mapped[int | None] = mapped_column(
        ForeignKey("wheelchairs.id", ondelete="SET NULL"), default=None
    )
    scenario_id: Mapped[int] = mapped_column(ForeignKey("scenarios.id", ondelete="RESTRICT"))
    scheduled_at: Mapped[dt.datetime] = mapped_column(index=True)
    planned_duration_s: Mapped[float | None] = mapped_column(Float, default=None)
    rider: Mapped[str | None] = mapped_column(String(64), default=None)
    """None: the patient pushes; else a virtual rider's name (rehearsal, demos)."""
    mode: Mapped[str] = mapped_column(String(16), default="admittance")
    controller: Mapped[str] = mapped_column(String(8), default="lqr")
    seed: Mapped[int] = mapped_column(Integer, default=0)
    notes: Mapped[str] = mapped_column(Text, default="")
    state: Mapped[str] = mapped_column(String(16), default="scheduled", index=True)
    started_at: Mapped[dt.datetime | None] = mapped_column(default=None)
    ended_at: Mapped[dt.datetime | None] = mapped_column(default=None)
    engine_t0_s: Mapped[float | None] = mapped_column(Float, default=None)
    """Engine clock at the first recorded sample: telemetry times are relative to it."""
    samples: Mapped[int] = mapped_column(Integer, default=0)
    lost_samples: Mapped[int] = mapped_column(Integer, default=0)
    summary: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    """Calibration, real-time flags and end-of-session figures."""
    created_by_id: Mapped[int | None] = mapped_column(
        ForeignKey("users.id", ondelete="SET NULL"), default=None
    )
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    updated_at: Mapped[dt.datetime] = mapped_column(default=utcnow, onupdate=utcnow)
    patient: Mapped[Patient] = relationship()
    scenario: Mapped[Scenario] = relationship()
    wheelchair: Mapped[Wheelchair | None] = relationship()


class TelemetryChunk(Base):
    """Consecutive samples ``seq_first..seq_last`` of one session, packed."""

    __tablename__ = "telemetry_chunks"
    __table_args__ = (
        UniqueConstraint("session_id", "seq_first"),
        Index("ix_telemetry_chunks_session_t", "session_id", "t_first_s"),
    )
    id: Mapped[int] = mapped_column(primary_key=True)
    session_id: Mapped[int] = mapped_column(ForeignKey("sessions.id", ondelete="CASCADE"))
    seq_first: Mapped[int] = mapped_column(Integer)
    seq_last: Mapped[int] = mapped_column(Integer)
    t_first_s: Mapped[float] = mapped_column(Float)
    t_last_s: Mapped[float] = mapped_column(Float)
    count: Mapped[int] = mapped_column(Integer)
    data: Mapped[bytes] = mapped_column(LargeBinary)


class SessionEvent(Base):
    """State changes, faults, goals, control actions (pushes later), in session time."""

    __tablename__ = "session_events"
    id: Mapped[int] = mapped_column(primary_key=True)
    session_id: Mapped[int | None] = mapped_column(
        ForeignKey("sessions.id", ondelete="CASCADE"), index=True, default=None
    )
    at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    t_s: Mapped[float | None] = mapped_column(Float, default=None)
    kind: Mapped[str] = mapped_column(String(32))
    message: Mapped[str] = mapped_column(Text, default="")
    data: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)


class AuditEntry(Base):
    """Who did what, when: every control action and every data change."""

    __tablename__ = "audit_log"
    id: Mapped[int] = mapped_column(primary_key=True)
    at: Mapped[dt.datetime] = mapped_column(default=utcnow, index=True)
    user_id: Mapped[int | None] = mapped_column(
        ForeignKey("users.id", ondelete="SET NULL"), default=None
    )
    username: Mapped[str] = mapped_column(String(64), default="")
    action: Mapped[str] = mapped_column(String(64))
    target_type: Mapped[str] = mapped_column(String(32), default="")
    target_id: Mapped[str] = mapped_column(String(64), default="")
    detail: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    client: Mapped[str] = mapped_column(String(64), default="")
