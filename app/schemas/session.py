"""Sessions at the API edge."""

from __future__ import annotations

import datetime as dt
from typing import Any, Literal

from pydantic import AwareDatetime, BaseModel, ConfigDict, Field, field_validator

from engine.rider_profile import builtin_rider_names

SessionState = Literal["scheduled", "running", "paused", "completed", "aborted", "interrupted"]


def _check_rider(value: str | None) -> str | None:
    if value is None:
        return None
    names = builtin_rider_names()
    if value not in names:
        raise ValueError(f"unknown virtual rider {value!r}; built in: {', '.join(names)}")
    return value


class SessionCreate(BaseModel):
    patient_id: int = Field(ge=1, examples=[1])
    wheelchair_id: int | None = Field(
        None, ge=1, description="one of the patient's wheelchairs; null: engine defaults"
    )
    scenario_id: int = Field(ge=1, examples=[1])
    scheduled_at: AwareDatetime = Field(examples=["2026-12-14T09:30:00Z"])
    planned_duration_s: float | None = Field(
        None, gt=0.0, le=4 * 3600.0, description="stop by itself after this long [s]"
    )
    rider: str | None = Field(
        None,
        description="null: the patient pushes; else a virtual rider (rehearsal, demos)",
        examples=["steady"],
    )
    mode: Literal["admittance", "paper"] = "admittance"
    controller: Literal["lqr", "pid"] = "lqr"
    seed: int = Field(0, ge=0, le=2**31 - 1)
    notes: str = Field("", max_length=10000)

    _rider = field_validator("rider")(_check_rider)


class SessionUpdate(BaseModel):
    """Any field while scheduled; only ``notes`` once the session has run."""

    wheelchair_id: int | None = Field(None, ge=1)
    scenario_id: int | None = Field(None, ge=1)
    scheduled_at: AwareDatetime | None = None
    planned_duration_s: float | None = Field(None, gt=0.0, le=4 * 3600.0)
    rider: str | None = None
    mode: Literal["admittance", "paper"] | None = None
    controller: Literal["lqr", "pid"] | None = None
    seed: int | None = Field(None, ge=0, le=2**31 - 1)
    notes: str | None = Field(None, max_length=10000)

    _rider = field_validator("rider")(_check_rider)


class SessionPublic(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: int
    patient_id: int
    wheelchair_id: int | None
    scenario_id: int
    scheduled_at: dt.datetime
    planned_duration_s: float | None
    rider: str | None
    mode: str
    controller: str
    seed: int
    notes: str
    state: SessionState
    started_at: dt.datetime | None
    ended_at: dt.datetime | None
    samples: int
    lost_samples: int
    summary: dict[str, Any]
    created_at: dt.datetime
    updated_at: dt.datetime


class StopRequest(BaseModel):
    outcome: Literal["completed", "aborted"] = Field(
        "completed", description="aborted: the session was cut short (a fault ends it so too)"
    )


class ControlResult(BaseModel):
    session: SessionPublic | None = None
    engine_state: str
    message: str


class EventPublic(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: int
    session_id: int | None
    at: dt.datetime
    t_s: float | None
    kind: str
    message: str
    data: dict[str, Any]
