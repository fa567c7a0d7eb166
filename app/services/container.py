"""What the running app holds: built in the lifespan, reached through ``app.state.services``."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from sqlalchemy.orm import Session, sessionmaker

from app.settings import Settings


@dataclass
class Services:
    settings: Settings
    session_factory: sessionmaker[Session]
    engine: Any = None
    """``app.services.engine_service.EngineService`` (None when ``rig`` is ``none``)."""
    recorder: Any = None
    """``app.services.recorder.SessionRecorder``."""
    bus: Any = None
    """``app.services.events.EventBus``: events for the live WebSocket."""
    login_limiter: Any = None
    """``app.security.ratelimit.LoginRateLimiter``."""
    viewer: Any = None
    extras: dict[str, Any] = field(default_factory=dict)
