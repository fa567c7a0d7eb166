"""``wheelsim db upgrade | current | check``: the clinic database's schema version.

``upgrade`` runs Alembic's migrations up to head; ``current`` shows the database's revision
beside head; ``check`` exits 2 with one line unless the database is at head (the same check
the app makes before it starts). ``--db`` defaults to the app's own database
(``WHEELSIM_DB_URL``, else SQLite in ``WHEELSIM_DATA_DIR``). ``current`` and ``check``
never create a database: a missing SQLite file is reported, not made.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, TypeVar

from pydantic import ValidationError
from sqlalchemy import Engine
from sqlalchemy.engine import make_url
from sqlalchemy.exc import ArgumentError
from sqlalchemy.orm import Session

from app.cli.db_errors import database_errors, shown
from app.cli.errors import UsageError
from app.cli.output import print_json, print_table
from app.db import migrate
from app.db.engine import make_engine, make_session_factory

T = TypeVar("T")


def add_parser(sub: Any) -> None:
    p = sub.add_parser("db", help="the clinic database: upgrade its schema, show or check it")
    # No dest: a missing subcommand then reads "required: {upgrade,current,check}".
    dsub = p.add_subparsers(required=True)
    u = dsub.add_parser("upgrade", help="migrate the database to this version's schema")
    _add_db_option(u)
    u.set_defaults(func=run_upgrade)
    c = dsub.add_parser("current", help="the database's schema revision beside head")
    _add_db_option(c)
    c.add_argument("--json", action="store_true")
    c.set_defaults(func=run_current)
    k = dsub.add_parser("check", help="exit 2 unless the database is at head")
    _add_db_option(k)
    k.set_defaults(func=run_check)


def _add_db_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--db",
        metavar="URL",
        help="SQLAlchemy URL (default: WHEELSIM_DB_URL, else SQLite in the data directory)",
    )


def _url(args: argparse.Namespace) -> str:
    if args.db:
        url: str = args.db
    else:
        from app.settings import Settings

        try:
            url = Settings().database_url
        except ValidationError as exc:
            first = exc.errors()[0]
            where = ".".join(str(p) for p in first["loc"])
            raise UsageError(f"settings: WHEELSIM_{where.upper()}: {first['msg']}") from None
    try:
        make_url(url)
    except ArgumentError:
        raise UsageError(f"--db: not a database URL: {url!r}") from None
    return url


def _missing_sqlite_file(url: str) -> Path | None:
    """The SQLite file ``url`` names, if it does not exist (connecting would create it)."""
    parsed = make_url(url)
    if parsed.get_backend_name() != "sqlite" or parsed.database in (None, "", ":memory:"):
        return None
    path = Path(parsed.database)
    return None if path.exists() else path


@contextmanager
def open_session_factory(url: str) -> Iterator[Callable[[], Session]]:
    """A session factory on ``url``'s database, which must exist at the current schema."""
    missing = _missing_sqlite_file(url)
    if missing is not None:  # connecting would create an empty file
        raise UsageError(f"no database at {missing}: {migrate.UPGRADE_HINT}")
    engine = make_engine(url)
    try:
        try:
            migrate.check_schema(engine)
        except migrate.SchemaOutOfDate as exc:
            raise UsageError(str(exc)) from None
        yield make_session_factory(engine)
    finally:
        engine.dispose()


def _with_engine(url: str, fn: Callable[[Engine], T]) -> T:
    with database_errors(url):
        engine = make_engine(url)
        try:
            return fn(engine)
        finally:
            engine.dispose()


def run_upgrade(args: argparse.Namespace) -> int:
    url = _url(args)
    with database_errors(url):
        head = migrate.head_revision()
    before = None if _missing_sqlite_file(url) else _with_engine(url, migrate.current_revision)
    if before is not None and not migrate.is_known_revision(before):
        # Alembic would say only "Can't locate revision identified by …".
        raise UsageError(migrate.unknown_revision_message(shown(url), before))
    with database_errors(url):
        migrate.upgrade(url)
    if before == head:
        print(f"database {shown(url)} is already at head {head}")
    else:
        print(f"database {shown(url)} upgraded from {before or 'empty'} to head {head}")
    return 0


def run_current(args: argparse.Namespace) -> int:
    url = _url(args)
    with database_errors(url):
        head = migrate.head_revision()
    missing = _missing_sqlite_file(url)
    current = None if missing else _with_engine(url, migrate.current_revision)
    row = {
        "database": shown(url),
        "exists": missing is None,
        "current": current,
        "head": head,
        "up_to_date": current == head,
    }
    if args.json:
        print_json(row)
        return 0
    print_table(
        "Database schema",
        ["database", "current", "head", "up to date"],
        [(row["database"], current or ("no file" if missing else "none"), head, current == head)],
    )
    return 0


def run_check(args: argparse.Namespace) -> int:
    url = _url(args)
    missing = _missing_sqlite_file(url)
    if missing is not None:
        raise UsageError(f"no database at {missing}: {migrate.UPGRADE_HINT}")
    try:
        _with_engine(url, migrate.check_schema)
    except migrate.SchemaOutOfDate as exc:
        raise UsageError(str(exc)) from None
    print(f"database {shown(url)} is at head {migrate.head_revision()}")
    return 0
