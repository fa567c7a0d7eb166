"""``wheelsim user add | list``: staff accounts, from the command line (the first admin).

``user add`` takes the password, in order of preference: typed twice on a terminal
(``getpass``, not echoed); one line on stdin with ``--password-stdin`` (for scripts —
never on the command line, where ``ps`` and shell history would keep it); or, when stdin
is not a terminal and no flag is given, a generated one printed once. The account rules
(user name characters, password ≥ 10 characters) are the API's own
(:class:`app.schemas.user.UserCreate`). ``--db`` defaults to the app's database.
"""

from __future__ import annotations

import argparse
import getpass
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from pydantic import ValidationError
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.cli.db_cmd import _add_db_option, _url, open_session_factory
from app.cli.db_errors import database_errors
from app.cli.errors import UsageError
from app.cli.output import print_json, print_table
from app.db.models import ROLES, User
from app.schemas.user import UserCreate, UserPublic
from app.security.passwords import MIN_PASSWORD_LENGTH, generate_password, hash_password
from app.services.audit import audit


def add_parser(sub: Any) -> None:
    p = sub.add_parser("user", help="staff accounts: add one, list them")
    usub = p.add_subparsers(required=True)
    a = usub.add_parser("add", help="create an account (asks for its password)")
    a.add_argument("name", metavar="NAME", help="user name: letters, digits, '.', '_', '-'")
    a.add_argument("--role", required=True, choices=ROLES)
    a.add_argument("--display-name", default="", metavar="TEXT")
    a.add_argument(
        "--password-stdin", action="store_true", help="read the password as one line of stdin"
    )
    _add_db_option(a)
    a.add_argument("--json", action="store_true")
    a.set_defaults(func=run_add)
    ls = usub.add_parser("list", help="the accounts, without their passwords")
    _add_db_option(ls)
    ls.add_argument("--json", action="store_true")
    ls.set_defaults(func=run_list)


def _read_password(args: argparse.Namespace) -> tuple[str, bool]:
    """The new password and whether it was generated (and so must be shown)."""
    if args.password_stdin:
        line = sys.stdin.readline()
        password = line.removesuffix("\n").removesuffix("\r")
        if not password:
            raise UsageError("--password-stdin: stdin held no password")
        return password, False
    if sys.stdin.isatty():
        password = getpass.getpass(f"password for {args.name}: ")
        if getpass.getpass("again: ") != password:
            raise UsageError("the two passwords differ")
        return password, False
    return generate_password(), True


def _validated(args: argparse.Namespace, password: str) -> UserCreate:
    try:
        return UserCreate(
            username=args.name, display_name=args.display_name, role=args.role, password=password
        )
    except ValidationError as exc:
        err = exc.errors()[0]
        field = {"username": "NAME", "display_name": "--display-name"}.get(
            str(err["loc"][0]), str(err["loc"][0])
        )
        raise UsageError(f"{field}: {err['msg']}") from None


@contextmanager
def _open_session(url: str) -> Iterator[Session]:
    """A session on ``url``'s database, which must be at the current schema."""
    with open_session_factory(url) as factory, factory() as db:
        yield db


def _operator() -> str:
    """Who ran the command, for the audit log (``cli:<OS user>``)."""
    try:
        return f"cli:{getpass.getuser()}"
    except (KeyError, OSError):  # no passwd entry and no $USER (some containers)
        return "cli"


def run_add(args: argparse.Namespace) -> int:
    url = _url(args)
    # Everything but the password is checked before anyone types one.
    _validated(args, "x" * MIN_PASSWORD_LENGTH)
    with database_errors(url), _open_session(url) as db:
        clash = db.scalar(select(User.id).where(func.lower(User.username) == args.name.lower()))
        if clash is not None:
            raise UsageError(f"user name {args.name!r} is taken")
        password, generated = _read_password(args)
        body = _validated(args, password)
        user = User(
            username=body.username,
            display_name=body.display_name,
            role=body.role,
            password_hash=hash_password(body.password),
            active=True,
        )
        db.add(user)
        db.flush()
        detail = {"username": user.username, "role": user.role}
        audit(db, None, "user.create", "user", user.id, detail, username=_operator())
        db.commit()
        public = UserPublic.model_validate(user).model_dump(mode="json")
    if args.json:
        print_json({**public, "password": password if generated else None})
        return 0
    print(f"created {public['role']} {public['username']} (id {public['id']})")
    if generated:
        print(f"password: {password}   (shown only now)")
    return 0


def run_list(args: argparse.Namespace) -> int:
    url = _url(args)
    with database_errors(url), _open_session(url) as db:
        rows = [
            UserPublic.model_validate(u).model_dump(mode="json")
            for u in db.scalars(select(User).order_by(User.id))
        ]
    if args.json:
        print_json(rows)
        return 0
    print_table(
        "Users",
        ["id", "user name", "display name", "role", "active", "created"],
        [
            (r["id"], r["username"], r["display_name"], r["role"], r["active"], r["created_at"])
            for r in rows
        ],
    )
    return 0
