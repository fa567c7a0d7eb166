"""Shared FastAPI dependencies as ``Annotated`` aliases (``DbDep``, ``CurrentUser`` …).

Authentication: a login cookie or an ``Authorization: Bearer`` token
(:func:`app.security.auth.resolve_principal`). Roles: ``observer`` reads; ``clinician``
and ``admin`` change data and move the rig (``StaffWriter``); ``admin`` manages users.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, HTTPException, Request, status
from sqlalchemy.orm import Session

from app.db.models import User
from app.security.auth import Principal, resolve_principal
from app.services.container import Services


def get_services(request: Request) -> Services:
    services: Services = request.app.state.services
    return services


ServicesDep = Annotated[Services, Depends(get_services)]


def get_db(services: ServicesDep) -> Iterator[Session]:
    with services.session_factory() as db:
        yield db


DbDep = Annotated[Session, Depends(get_db)]


def get_principal(request: Request, db: DbDep) -> Principal:
    principal = resolve_principal(request, db)
    if principal is None:
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED,
            "not signed in (or signed off after inactivity)",
            headers={"WWW-Authenticate": "Bearer"},
        )
    return principal


PrincipalDep = Annotated[Principal, Depends(get_principal)]


def get_current_user(principal: PrincipalDep) -> User:
    return principal.user


CurrentUser = Annotated[User, Depends(get_current_user)]


def require_writer(user: CurrentUser) -> User:
    if user.role not in ("admin", "clinician"):
        raise HTTPException(
            status.HTTP_403_FORBIDDEN, f"role {user.role!r} may read but not change or move"
        )
    return user


StaffWriter = Annotated[User, Depends(require_writer)]


def require_admin(user: CurrentUser) -> User:
    if user.role != "admin":
        raise HTTPException(status.HTTP_403_FORBIDDEN, "only an admin may manage users")
    return user


AdminUser = Annotated[User, Depends(require_admin)]
