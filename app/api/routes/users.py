"""Staff accounts (``/api/users``), for admins only.

Accounts are never deleted — the audit log names them — only deactivated, which ends their
login sessions and revokes their API tokens. The clinic always keeps one active admin: a
change that would leave none is refused (409), so no one can lock everybody out.
"""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, HTTPException, Request, status
from sqlalchemy import func, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from app.api.deps import AdminUser, DbDep, PrincipalDep
from app.db.models import User
from app.schemas.common import PathId, errors
from app.schemas.user import UserCreate, UserPublic, UserUpdate
from app.security.auth import end_user_sessions, revoke_user_tokens
from app.security.passwords import hash_password
from app.services.audit import audit


def _detail(text: str) -> dict[str, Any]:
    return {"description": text, "content": {"application/json": {"example": {"detail": text}}}}


router = APIRouter(
    prefix="/api/users",
    tags=["users"],
    responses={
        401: _detail("not signed in (or signed off after inactivity)"),
        403: _detail("only an admin may manage users"),
    },
)


_NOT_FOUND: dict[int | str, dict[str, Any]] = {404: _detail("no user 42")}
_LAST_ADMIN = _detail("j.doe is the last active admin: make another user admin first")


def _get_user(db: Session, user_id: int) -> User:
    user = db.get(User, user_id)
    if user is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no user {user_id}")
    return user


def _name_taken(db: Session, username: str) -> HTTPException | None:
    # Case-blind: "J.Doe" beside "j.doe" would be two accounts no one can tell apart.
    clash = db.scalar(select(User.id).where(func.lower(User.username) == username.lower()))
    if clash is None:
        return None
    return HTTPException(status.HTTP_409_CONFLICT, f"user name {username!r} is taken")


def _keep_an_admin(db: Session, user: User, role: str, active: bool) -> None:
    """Refuse (409) to turn the last active admin into something else."""
    if not (user.role == "admin" and user.active) or (role == "admin" and active):
        return
    others = db.scalar(
        select(func.count())
        .select_from(User)
        .where(User.role == "admin", User.active.is_(True), User.id != user.id)
    )
    if not others:
        raise HTTPException(
            status.HTTP_409_CONFLICT,
            f"{user.username} is the last active admin: make another user admin first",
        )


def _deactivate(db: Session, user: User) -> dict[str, int]:
    user.active = False
    return {
        "sessions_ended": end_user_sessions(db, user.id),
        "tokens_revoked": revoke_user_tokens(db, user.id),
    }


@router.get("")
def list_users(_admin: AdminUser, db: DbDep) -> list[UserPublic]:
    return [UserPublic.model_validate(u) for u in db.scalars(select(User).order_by(User.id))]


@router.post(
    "",
    status_code=status.HTTP_201_CREATED,
    responses={**errors(400), 409: _detail("user name 'j.doe' is taken")},
)
def create_user(body: UserCreate, admin: AdminUser, request: Request, db: DbDep) -> UserPublic:
    taken = _name_taken(db, body.username)
    if taken is not None:
        raise taken
    user = User(
        username=body.username,
        display_name=body.display_name,
        role=body.role,
        password_hash=hash_password(body.password),
        active=True,
    )
    db.add(user)
    try:
        db.flush()
    except IntegrityError:  # created by a concurrent request since the check
        db.rollback()
        raise HTTPException(
            status.HTTP_409_CONFLICT, f"user name {body.username!r} is taken"
        ) from None
    audit(
        db,
        admin,
        "user.create",
        "user",
        user.id,
        {"username": user.username, "role": user.role},
        request,
    )
    db.commit()
    return UserPublic.model_validate(user)


@router.get("/{user_id}", responses=_NOT_FOUND)
def read_user(user_id: PathId, _admin: AdminUser, db: DbDep) -> UserPublic:
    return UserPublic.model_validate(_get_user(db, user_id))


@router.patch("/{user_id}", responses={**errors(400), **_NOT_FOUND, 409: _LAST_ADMIN})
def update_user(
    user_id: PathId,
    body: UserUpdate,
    admin: AdminUser,
    principal: PrincipalDep,
    request: Request,
    db: DbDep,
) -> UserPublic:
    """Change role, display name, active or password (null or absent: unchanged).

    A password reset ends the user's login sessions (but the caller's own current one).
    """
    user = _get_user(db, user_id)
    new = body.model_dump(exclude_none=True)
    role = new.get("role", user.role)
    active = new.get("active", user.active)
    _keep_an_admin(db, user, role, active)
    changed: dict[str, Any] = {}
    for field in ("display_name", "role"):
        if field in new and new[field] != getattr(user, field):
            changed[field] = [getattr(user, field), new[field]]
            setattr(user, field, new[field])
    if "password" in new:
        user.password_hash = hash_password(new["password"])
        changed["password"] = "reset"
        changed["sessions_ended"] = end_user_sessions(
            db, user.id, keep_id=principal.login_session_id
        )
    if active != user.active:
        changed["active"] = [user.active, active]
        if active:
            user.active = True
        else:
            changed.update(_deactivate(db, user))
    if changed:
        audit(db, admin, "user.update", "user", user.id, changed, request)
        db.commit()
    return UserPublic.model_validate(user)


@router.delete(
    "/{user_id}", status_code=status.HTTP_204_NO_CONTENT, responses={**_NOT_FOUND, 409: _LAST_ADMIN}
)
def deactivate_user(user_id: PathId, admin: AdminUser, request: Request, db: DbDep) -> None:
    """Deactivate (accounts are kept for the audit log); ends sessions, revokes tokens."""
    user = _get_user(db, user_id)
    if not user.active:
        return
    _keep_an_admin(db, user, user.role, active=False)
    detail = _deactivate(db, user)
    audit(db, admin, "user.deactivate", "user", user.id, detail, request)
    db.commit()
