"""Staff accounts at the API edge (Create / Update / Public), the login and API tokens.

No model here carries a password hash, and request models refuse unknown fields (a client
sending ``password_hash`` or ``id`` gets a 422, not a silently ignored field).
"""

from __future__ import annotations

import datetime as dt
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, StrictBool

from app.security.passwords import MAX_PASSWORD_LENGTH, MIN_PASSWORD_LENGTH

Role = Literal["admin", "clinician", "observer"]
USERNAME_PATTERN = r"^[A-Za-z0-9._-]+$"
USERNAME_MAX = 64


class UserCreate(BaseModel):
    model_config = ConfigDict(extra="forbid")
    username: str = Field(
        min_length=1, max_length=USERNAME_MAX, pattern=USERNAME_PATTERN, examples=["j.doe"]
    )
    display_name: str = Field("", max_length=128, examples=["Jo Doe (PT)"])
    role: Role = Field(examples=["clinician"])
    password: str = Field(
        min_length=MIN_PASSWORD_LENGTH,
        max_length=MAX_PASSWORD_LENGTH,
        description=f"at least {MIN_PASSWORD_LENGTH} characters",
        examples=["correct-horse-battery"],
    )


class UserUpdate(BaseModel):
    """Only the fields sent change. ``password`` resets it (the user's other sessions end)."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={"examples": [{"role": "observer"}, {"active": False}]},
    )
    display_name: str | None = Field(None, max_length=128)
    role: Role | None = None
    active: StrictBool | None = None
    password: str | None = Field(
        None,
        min_length=MIN_PASSWORD_LENGTH,
        max_length=MAX_PASSWORD_LENGTH,
        description=f"a new password, at least {MIN_PASSWORD_LENGTH} characters",
    )


class UserPublic(BaseModel):
    model_config = ConfigDict(
        from_attributes=True,
        json_schema_extra={
            "examples": [
                {
                    "id": 3,
                    "username": "j.doe",
                    "display_name": "Jo Doe (PT)",
                    "role": "clinician",
                    "active": True,
                    "created_at": "2025-01-15T09:30:00Z",
                }
            ]
        },
    )
    id: int
    username: str
    display_name: str
    role: Role
    active: bool
    created_at: dt.datetime


class LoginRequest(BaseModel):
    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={"examples": [{"username": "j.doe", "password": "correct-horse"}]},
    )
    username: str = Field(min_length=1, max_length=USERNAME_MAX, pattern=USERNAME_PATTERN)
    password: str = Field(min_length=1, max_length=MAX_PASSWORD_LENGTH)


class LoginReply(BaseModel):
    user: UserPublic
    csrf_token: str = Field(
        description="send it as the X-CSRF-Token header of every POST/PUT/PATCH/DELETE",
        examples=["v9Qm2h8rW1c0bq3Zf6JY1uT0XyQ5k2L8nN4pR7sD0aE"],
    )
    idle_logoff_s: float = Field(
        description="the session ends after this long without a request", examples=[900.0]
    )


class MeReply(BaseModel):
    user: UserPublic
    via: Literal["cookie", "token"] = Field(examples=["cookie"])
    csrf_token: str | None = Field(
        description="the login session's CSRF token; null for bearer-token requests",
        examples=["v9Qm2h8rW1c0bq3Zf6JY1uT0XyQ5k2L8nN4pR7sD0aE"],
    )
    idle_logoff_s: float = Field(examples=[900.0])


class ApiTokenCreate(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str = Field(min_length=1, max_length=128, examples=["scheduling script"])


class ApiTokenPublic(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: int = Field(examples=[7])
    name: str = Field(examples=["scheduling script"])
    created_at: dt.datetime
    last_used_at: dt.datetime | None = Field(examples=[None])
    revoked: bool = Field(examples=[False])


class ApiTokenCreated(BaseModel):
    id: int = Field(examples=[7])
    name: str = Field(examples=["scheduling script"])
    created_at: dt.datetime
    token: str = Field(
        description="send as `Authorization: Bearer <token>`; shown only in this reply",
        examples=["Jf3x0b6uX2cQ1rT9yZ8wV7aS4dF5gH6jK7lM8nB9vC0"],
    )
