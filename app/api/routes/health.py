"""``GET /api/health``: engine state and loop figures, database, recorder (no login: a
monitoring probe reads it; it holds no patient data)."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter
from sqlalchemy import text

from app.api.deps import ServicesDep
from drivers.native import status as native_status

router = APIRouter(prefix="/api", tags=["health"])


@router.get("/health")
def health(services: ServicesDep) -> dict[str, Any]:
    database: dict[str, Any] = {"ok": False}
    try:
        with services.session_factory() as db:
            db.execute(text("SELECT 1"))
            bind = db.get_bind()
            database = {"ok": True, "backend": bind.dialect.name}
            # Checked at start-up (the app refuses an out-of-date schema) and fixed while
            # it runs: read once, not per probe (an Alembic context costs milliseconds).
            revision = services.extras.get("schema_revision")
            if revision is None:
                try:
                    from app.db.migrate import current_revision

                    revision = current_revision(bind)  # type: ignore[arg-type]
                    services.extras["schema_revision"] = revision
                except Exception as exc:  # a probe reports, it never fails
                    database["revision_error"] = str(exc)
            database["revision"] = revision
    except Exception as exc:
        database["error"] = str(exc)
    engine = services.engine.status() if services.engine is not None else {"state": "none"}
    recorder: dict[str, Any] = {}
    rec = services.recorder
    if rec is not None:
        recorder = {
            "session_id": rec.session_id,
            "pending_samples": rec.pending_samples,
            "failed_flushes": rec.failed_flushes,
            "discarded_samples": rec.discarded_samples,
        }
    ok = database["ok"] and (services.engine is None or bool(engine.get("alive")))
    return {
        "status": "ok" if ok else "degraded",
        "engine": engine,
        "database": database,
        "recorder": recorder,
        "viewer": services.extras.get("viewer_url"),
        # Whether this (web) process runs the tick's modules compiled (drivers/native.py);
        # the engine process decides again from the same sources and environment when it
        # starts, so the two differ only if a source was edited in between.
        "compiled": native_status().to_dict(),
    }
