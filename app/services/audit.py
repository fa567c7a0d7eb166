"""The audit log: who did what, when. Added in the same transaction as the change it
describes, so a change and its audit entry are committed together or not at all."""

from __future__ import annotations

from typing import Any

from fastapi import Request
from sqlalchemy.orm import Session

from app.db.models import AuditEntry, User


def client_of(request: Request | None) -> str:
    if request is None or request.client is None:
        return ""
    return f"{request.client.host}"


def audit(
    db: Session,
    user: User | None,
    action: str,
    target_type: str = "",
    target_id: object = "",
    detail: dict[str, Any] | None = None,
    request: Request | None = None,
    username: str = "",
) -> AuditEntry:
    """Add one entry (the caller commits). ``username`` names an unknown user (a failed login)."""
    entry = AuditEntry(
        user_id=user.id if user is not None else None,
        username=user.username if user is not None else username,
        action=action,
        target_type=target_type,
        target_id=str(target_id) if target_id != "" else "",
        detail=detail or {},
        client=client_of(request),
    )
    db.add(entry)
    return entry
