"""Patients and their wheelchairs at the API edge (Create / Update / Public)."""

from __future__ import annotations

import datetime as dt
from typing import Annotated

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, StrictFloat

from app.schemas.common import IsoDate, omittable

DEFAULT_YAW_INERTIA_PER_KG = 7.5 / 90.0
"""Yaw inertia estimate [kg·m² per kg of chair + user]: the engine's default 7.5 kg·m² at
90 kg (WheelSims' complete model: 8 kg·m² at 96.6 kg gives the same 0.083)."""


class WheelchairBase(BaseModel):
    name: str = Field(min_length=1, max_length=128, examples=["Küschall K-Series"])
    chair_mass_kg: StrictFloat = Field(ge=5.0, le=150.0, examples=[12.5])
    wheel_radius_m: StrictFloat = Field(ge=0.15, le=0.4, examples=[0.305])
    rim_radius_m: StrictFloat = Field(ge=0.1, le=0.4, examples=[0.27])
    track_width_m: StrictFloat = Field(ge=0.3, le=1.0, examples=[0.56])
    com_offset_m: StrictFloat = Field(ge=0.0, le=0.6, examples=[0.12])
    yaw_inertia_kgm2: StrictFloat | None = Field(
        None,
        ge=1.0,
        le=60.0,
        description="chair + user about the COM; null: estimated from the total mass",
        examples=[None],
    )
    notes: str = Field("", max_length=4000)


class WheelchairCreate(WheelchairBase):
    pass


class WheelchairUpdate(BaseModel):
    """Only the fields sent change; only ``yaw_inertia_kgm2`` may be null (estimate it)."""

    name: str = omittable(min_length=1, max_length=128)
    chair_mass_kg: StrictFloat = omittable(ge=5.0, le=150.0)
    wheel_radius_m: StrictFloat = omittable(ge=0.15, le=0.4)
    rim_radius_m: StrictFloat = omittable(ge=0.1, le=0.4)
    track_width_m: StrictFloat = omittable(ge=0.3, le=1.0)
    com_offset_m: StrictFloat = omittable(ge=0.0, le=0.6)
    yaw_inertia_kgm2: StrictFloat | None = Field(None, ge=1.0, le=60.0)
    notes: str = omittable(max_length=4000)


class WheelchairPublic(WheelchairBase):
    model_config = ConfigDict(from_attributes=True)
    id: int
    patient_id: int


class PatientBase(BaseModel):
    identifier: str = Field(
        min_length=1,
        max_length=64,
        pattern=r"^[A-Za-z0-9._/-]+$",
        description="the clinic's patient number",
        examples=["MRN-004211"],
    )
    full_name: str = Field(min_length=1, max_length=200, examples=["Alex Morgan"])
    birth_date: IsoDate | None = Field(None, examples=["1984-03-02"])
    body_mass_kg: StrictFloat = Field(ge=10.0, le=300.0, examples=[72.0])
    notes: str = Field("", max_length=10000, examples=["T10 complete SCI; trains twice a week"])


EARLIEST_BIRTH_DATE = dt.date(1900, 1, 1)


def _plausible_birth_date(value: dt.date) -> dt.date:
    # Today in the latest time zone on Earth (UTC+14): a birth date entered late at night
    # further west is never refused as "in the future".
    today = (dt.datetime.now(dt.UTC) + dt.timedelta(hours=14)).date()
    if value > today:
        raise ValueError(f"{value.isoformat()} is in the future")
    if value < EARLIEST_BIRTH_DATE:
        raise ValueError(f"{value.isoformat()} is before {EARLIEST_BIRTH_DATE.isoformat()}")
    return value


BirthDate = Annotated[IsoDate, AfterValidator(_plausible_birth_date)]
"""A birth date as entered: not in the future, not before 1900 (stored rows are not
re-checked when read)."""


class PatientCreate(PatientBase):
    birth_date: BirthDate | None = Field(None, examples=["1984-03-02"])
    wheelchairs: list[WheelchairCreate] = Field(default_factory=list, max_length=10)


class PatientUpdate(BaseModel):
    """Only the fields sent change; only ``birth_date`` may be null (unknown)."""

    identifier: str = omittable(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9._/-]+$")
    full_name: str = omittable(min_length=1, max_length=200)
    birth_date: BirthDate | None = None
    body_mass_kg: StrictFloat = omittable(ge=10.0, le=300.0)
    notes: str = omittable(max_length=10000)


class PatientPublic(PatientBase):
    model_config = ConfigDict(from_attributes=True)
    id: int
    created_at: dt.datetime
    updated_at: dt.datetime
    wheelchairs: list[WheelchairPublic]
