"""What every resource's edge shares: the id range, dates as ISO 8601 text, and the error
replies (``{"detail": "…"}``) with the ``responses=`` tables that document them.

Request bodies take JSON at its word: their numbers are ``StrictFloat`` and
:data:`JsonInt` (pydantic would otherwise take ``true`` as 1), a date or a time is ISO 8601
text (pydantic
would otherwise read a number as a Unix timestamp), and a PATCH field that may be left out
but not emptied is :func:`omittable` (null is refused, and the schema says so). A malformed
field is a 422 that names it, never a value nobody sent.
"""

from __future__ import annotations

import datetime as dt
import re
from typing import Annotated, Any

from fastapi import Path
from pydantic import AwareDatetime, BaseModel, BeforeValidator, Field, StrictInt

MAX_ID = 2**53 - 1
"""The largest id (and offset) a request may name: JSON's exact-integer range (JavaScript's
``Number.MAX_SAFE_INTEGER``), well inside the database's signed 64 bits. A larger number is
a 422 naming the field, not an overflow in the database driver (a 500). Not 2**63 - 1: the
OpenAPI renders body bounds as floats, and that bound would round up past the limit."""

_NUMBER = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?")


def _iso_text(value: Any) -> Any:
    if isinstance(value, int | float) or (isinstance(value, str) and _NUMBER.fullmatch(value)):
        raise ValueError("expected ISO 8601 text (e.g. 2026-12-14 or 2026-12-14T09:30:00Z)")
    return value


def _integral(value: Any) -> Any:
    return int(value) if isinstance(value, float) and value.is_integer() else value


JsonInt = Annotated[StrictInt, BeforeValidator(_integral)]
"""An integer as JSON Schema has it: ``3`` or ``3.0``, never ``true``, ``"3"`` or ``3.5``."""
ResourceId = Annotated[StrictInt, Field(ge=1, le=MAX_ID), BeforeValidator(_integral)]
"""A row's id in a body, as :data:`JsonInt`. (Bounds written before the validator: after
it, or on ``JsonInt | None``, pydantic prints them into the OpenAPI as unknown ``ge``/``le``
keywords instead of ``minimum``/``maximum``.)"""

PathId = Annotated[int, Path(ge=1, le=MAX_ID)]
"""A row's id in a URL path: 1 … MAX_ID, else a 422 naming the path parameter."""

IsoDate = Annotated[dt.date, BeforeValidator(_iso_text)]
"""A calendar date as ``YYYY-MM-DD``."""
IsoDatetime = Annotated[AwareDatetime, BeforeValidator(_iso_text)]
"""An instant as ISO 8601 text with its time zone (``…Z`` or ``…+01:00``)."""


def omittable(**constraints: Any) -> Any:
    """A PATCH field that may be left out (``model_dump(exclude_unset=True)`` drops it) but
    not sent as null: declare it with its plain type, ``name: str = omittable(max_length=9)``.

    Its default is None only so that it may be absent; pydantic never validates a default,
    so an explicit null still fails the type with a 422 naming the field. (Typed ``Any``:
    ``Field(None)`` on a ``str`` field would be a type error for mypy.)
    """
    return Field(None, **constraints)


class ErrorReply(BaseModel):
    """Every refusal but a 422: one line a user can act on."""

    detail: str = Field(examples=["patient 42 not found"])


_WHY = {
    400: "the body is not readable JSON (e.g. not UTF-8)",
    401: "not signed in (or signed off after inactivity)",
    403: "the role may not do this (or a cookie request lacks its X-CSRF-Token)",
    404: "no such resource (the detail names the id)",
    409: "the resource's state forbids it (the detail says why)",
    503: "the engine is not running (rig none, or it failed)",
}


def errors(*codes: int) -> dict[int | str, dict[str, Any]]:
    """A route's ``responses=``: each status with its :class:`ErrorReply` body."""
    return {code: {"model": ErrorReply, "description": _WHY[code]} for code in codes}
