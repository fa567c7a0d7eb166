"""Sessions at the API edge."""

from __future__ import annotations

import datetime as dt
from typing import Annotated, Any, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, StrictFloat

from app.schemas.common import IsoDatetime, JsonInt, ResourceId, omittable
from engine.rider_profile import builtin_rider_names

SessionState = Literal["scheduled", "running", "paused", "completed", "aborted", "interrupted"]


def _check_rider(value: str) -> str:
    names = builtin_rider_names()
    if value not in names:
        raise ValueError(f"unknown virtual rider {value!r}; built in: {', '.join(names)}")
    return value


RiderName = Annotated[
    str,
    AfterValidator(_check_rider),
    Field(json_schema_extra={"enum": list(builtin_rider_names())}),
]
"""A built-in virtual rider (the schema lists them, so a client can offer the choice)."""


class SessionCreate(BaseModel):
    patient_id: ResourceId = Field(examples=[1])
    wheelchair_id: ResourceId | None = Field(
        None, description="one of the patient's wheelchairs; null: engine defaults"
    )
    scenario_id: ResourceId = Field(examples=[1])
    scheduled_at: IsoDatetime = Field(examples=["2026-12-14T09:30:00Z"])
    planned_duration_s: StrictFloat | None = Field(
        None, gt=0.0, le=4 * 3600.0, description="stop by itself after this long [s]"
    )
    rider: RiderName | None = Field(
        None,
        description="null: the patient pushes; else a virtual rider (rehearsal, demos)",
        examples=["steady"],
    )
    mode: Literal["admittance", "paper"] = "admittance"
    controller: Literal["lqr", "pid"] = "lqr"
    seed: JsonInt = Field(0, ge=0, le=2**31 - 1)
    notes: str = Field("", max_length=10000)


class SessionUpdate(BaseModel):
    """Any field while scheduled; only ``notes`` once the session has run. Only the fields
    sent change; null is for ``wheelchair_id``, ``planned_duration_s`` and ``rider``."""

    wheelchair_id: ResourceId | None = None
    scenario_id: ResourceId = omittable()
    scheduled_at: IsoDatetime = omittable()
    planned_duration_s: StrictFloat | None = Field(None, gt=0.0, le=4 * 3600.0)
    rider: RiderName | None = None
    mode: Literal["admittance", "paper"] = omittable()
    controller: Literal["lqr", "pid"] = omittable()
    seed: JsonInt = omittable(ge=0, le=2**31 - 1)
    notes: str = omittable(max_length=10000)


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
