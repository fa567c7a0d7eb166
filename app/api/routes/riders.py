"""``GET /api/riders``: the built-in virtual riders a session can use (rehearsal, demos)."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from app.api.deps import CurrentUser
from app.schemas.common import errors
from engine.rider_profile import list_riders

router = APIRouter(prefix="/api/riders", tags=["riders"])


@router.get("", responses=errors(401))
def riders(_user: CurrentUser) -> list[dict[str, Any]]:
    """Name, description, push rhythm and strength of each built-in virtual rider."""
    return list_riders()
