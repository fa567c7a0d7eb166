"""The web app's settings, validated once at start-up (pydantic-settings).

Read from the command line (``wheelsim serve`` fills them in), then ``WHEELSIM_*``
environment variables. Nothing here has an unsafe default: there is no default password,
the server binds to loopback, and the database lives in the user's own data directory.
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Literal

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict


def default_data_dir() -> Path:
    """``$XDG_DATA_HOME/wheelsim`` (``~/.local/share/wheelsim``): per-user, never the repo."""
    base = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return Path(base) / "wheelsim"


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="WHEELSIM_", extra="forbid")

    data_dir: Path = Field(default_factory=default_data_dir)
    db_url: str = ""
    """Any SQLAlchemy URL; empty means SQLite at ``data_dir/wheelsim.db``."""
    host: str = "127.0.0.1"
    port: int = Field(8000, ge=0, le=65535)
    rig: Literal["sim", "serial", "none"] = "sim"
    """``none`` runs the clinic without an engine (control routes answer 503)."""
    serial_port: str | None = None
    rate_hz: float = Field(1000.0, ge=100.0, le=4000.0)
    idle_logoff_s: float = Field(900.0, gt=0.0)
    """A login session unused this long is signed off (15 min, as clinical systems do)."""
    login_attempts_per_minute: int = Field(5, ge=1)
    """Failed logins per client and user name in any 60 s before that pair is blocked (for
    60 s, then 120 s, … up to 15 min); 4× this per client address across names; past 10× this
    per user name from everywhere, untrusted clients are slowed (app/security/ratelimit.py)."""
    secure_cookies: bool | None = None
    """Mark cookies Secure; ``None`` decides per request (HTTPS → Secure)."""
    recorder_flush_s: float = Field(0.25, gt=0.0, le=1.0)
    """The recorder commits at least this often: a killed server loses at most ~this much."""
    live_rate_hz: float = Field(50.0, ge=1.0, le=200.0)
    viewer: bool = True
    """Start the viser 3-D view (loopback only)."""
    demo: bool = False
    """Quick start: a demo patient and a virtual-rider session that starts at once."""
    viewer_port: int = Field(0, ge=0, le=65535)
    """0 picks a free port."""
    viewer_origin: str = "auto"
    """Where the live page embeds the 3-D view from: ``auto`` (the other loopback name when
    the page is on 127.0.0.1 or localhost, so the frame is another site with its own
    browser process; else the page's own origin), ``same``, or an origin such as
    ``https://view.clinic.example`` that reaches this same app (for a deployment)."""
    viewer_shadows: bool = False
    """The 3-D view's light casts shadows: worth it with a GPU; without one (software
    WebGL) its shadow maps cost every browser showing the view most of a frame."""

    @field_validator("viewer_origin")
    @classmethod
    def _viewer_origin(cls, value: str) -> str:
        value = value.strip()
        if value in ("auto", "same"):
            return value
        if not re.fullmatch(r"https?://[A-Za-z0-9.-]+(:[0-9]{1,5})?", value):
            raise ValueError(
                "viewer_origin must be auto, same or an origin like https://view.example:8443"
            )
        return value

    @field_validator("host")
    @classmethod
    def _host_not_empty(cls, value: str) -> str:
        if not value.strip():
            raise ValueError("host must not be empty")
        return value

    @property
    def database_url(self) -> str:
        if self.db_url:
            return self.db_url
        return f"sqlite:///{self.data_dir / 'wheelsim.db'}"
