"""Scenarios at the API edge: the document is the scenario file (docs/scenario-format.md)."""

from __future__ import annotations

import datetime as dt
from typing import Annotated, Any

from pydantic import BaseModel, Field

EXAMPLE_DOCUMENT: dict[str, Any] = {
    "format_version": 1,
    "title": "Short ramp",
    "description": "3 m flat, a 1:12 ramp up, 3 m flat",
    "terrain": {
        "kind": "track",
        "width_m": 2.0,
        "segments": [
            {"length_m": 3.0, "grade_pct": 0.0, "surface": "pavement"},
            {"length_m": 4.0, "grade_pct": 8.3333, "surface": "pavement"},
            {"length_m": 3.0, "grade_pct": 0.0, "surface": "pavement"},
        ],
    },
}


class ScenarioCreate(BaseModel):
    name: str = Field(
        min_length=1, max_length=64, pattern=r"^[a-z0-9_][a-z0-9_-]*$", examples=["short_ramp"]
    )
    document: dict[str, Any] = Field(examples=[EXAMPLE_DOCUMENT])


class ScenarioUpdate(BaseModel):
    document: dict[str, Any] = Field(examples=[EXAMPLE_DOCUMENT])


class ScenarioPublic(BaseModel):
    id: int
    name: str
    title: str
    description: str
    builtin: bool
    length_m: float
    max_grade_pct: float
    max_cross_slope_pct: float
    surfaces: list[str]
    goals: list[dict[str, Any]]
    default_rider: str
    created_at: dt.datetime
    updated_at: dt.datetime


XyPoint = Annotated[list[float], Field(min_length=2, max_length=2)]
"""``[x_m, y_m]``. Not ``tuple[float, float]``: its OpenAPI 3.1 ``prefixItems`` nested in
``items`` is rewritten by schemathesis 4.32 into a draft-4 tuple that its own 2020-12
validator then rejects, so no response carrying it could be checked."""


class ScenarioDetail(ScenarioPublic):
    document: dict[str, Any]
    route_xy_m: list[XyPoint]
