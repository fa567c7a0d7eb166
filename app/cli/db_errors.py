"""Database failures a user can fix, as one line (:class:`UsageError`, exit 2).

Shared by ``wheelsim db`` and ``wheelsim serve``: a file that is not a database, a
read-only location, a driver that is not installed, an unknown revision.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

from alembic.util.exc import CommandError
from sqlalchemy.engine import make_url
from sqlalchemy.exc import SQLAlchemyError

from app.cli.errors import UsageError
from app.db import migrate


def shown(url: str) -> str:
    """``url`` as it may be printed: the password hidden."""
    return make_url(url).render_as_string(hide_password=True)


def database_problem(url: str, exc: BaseException) -> str | None:
    """One line naming what is wrong with the database at ``url``, or None for a bug."""
    if isinstance(exc, CommandError | migrate.MigrationsMissing | migrate.SchemaOutOfDate):
        return str(exc)
    if isinstance(exc, ImportError):
        # SQLAlchemy imports the URL's driver (psycopg, …) on first use.
        return f"database {shown(url)}: driver not installed: {exc}"
    if isinstance(exc, OSError):
        # make_engine creating the SQLite file's directory.
        return f"database {shown(url)}: {exc.strerror}: {exc.filename}"
    if isinstance(exc, SQLAlchemyError):
        detail = str(getattr(exc, "orig", None) or exc).splitlines()[0]
        return f"database {shown(url)}: {detail}"
    return None


@contextmanager
def database_errors(url: str) -> Iterator[None]:
    """Turn the database failures of the block into a :class:`UsageError`."""
    try:
        yield
    except (
        CommandError,
        migrate.MigrationsMissing,
        migrate.SchemaOutOfDate,
        ImportError,
        OSError,
        SQLAlchemyError,
    ) as exc:
        problem = database_problem(url, exc)
        assert problem is not None
        raise UsageError(problem) from None
