"""The schema's version: upgrading a database with Alembic and checking it is current.

Alembic's scripts in the repository's ``migrations/`` own the schema; this module runs
them without ``alembic.ini`` or the working directory (the ``Config`` is built here, the
database passed in), and answers the start-up question "may the app use this database?":
:func:`check_schema` raises :class:`SchemaOutOfDate` unless the database is at head.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from alembic.util.exc import CommandError
from sqlalchemy import Engine, inspect

import app
from app.db.engine import make_engine
from app.db.models import Base

MIGRATIONS_DIR = Path(app.__file__).resolve().parents[1] / "migrations"
"""Alembic's script directory: beside the ``app`` package, in the repository."""

UPGRADE_HINT = "run `wheelsim db upgrade`"


class SchemaOutOfDate(Exception):
    """The database is not at this version's head revision; the message says what to do."""


class MigrationsMissing(RuntimeError):
    """The ``migrations/`` directory is not where this installation expects it."""


def _config() -> Config:
    # Read at call time, not import time, so tests can point it at another directory.
    script_location = MIGRATIONS_DIR
    if not (script_location / "env.py").is_file():
        raise MigrationsMissing(
            f"Alembic migrations not found at {script_location}: WheelSim must run from its "
            "source tree (an editable install), which holds migrations/ beside app/"
        )
    cfg = Config()
    cfg.set_main_option("script_location", str(script_location))
    return cfg


def _script() -> ScriptDirectory:
    return ScriptDirectory.from_config(_config())


def _run(url: str, fn: Any, revision: str) -> None:
    cfg = _config()
    engine = make_engine(url)
    try:
        with engine.connect() as connection:
            cfg.attributes["connection"] = connection
            fn(cfg, revision)
    finally:
        engine.dispose()


def upgrade(url: str, revision: str = "head") -> None:
    """Migrate the database at ``url`` (any SQLAlchemy URL) up to ``revision``.

    Raises ``alembic.util.exc.CommandError`` for a revision Alembic does not know.
    """
    _run(url, command.upgrade, revision)


def downgrade(url: str, revision: str) -> None:
    """Migrate the database at ``url`` down to ``revision`` (``"base"``: no tables at all)."""
    _run(url, command.downgrade, revision)


def current_revision(engine: Engine) -> str | None:
    """The database's Alembic revision; None when it was never migrated (or is at base)."""
    with engine.connect() as connection:
        return MigrationContext.configure(connection).get_current_revision()


def head_revision() -> str:
    """The newest revision this version of WheelSim ships."""
    head = _script().get_current_head()
    if head is None:
        raise MigrationsMissing(f"no Alembic revisions in {MIGRATIONS_DIR / 'versions'}")
    return head


def schema_diff(engine: Engine) -> list[Any]:
    """What differs between the database and the models (Alembic's autogenerate diff).

    Empty when they match. Compares types too, as ``migrations/env.py`` does.
    """
    with engine.connect() as connection:
        context = MigrationContext.configure(connection, opts={"compare_type": True})
        diff: list[Any] = compare_metadata(context, Base.metadata)
        return diff


def is_known_revision(revision: str) -> bool:
    """Whether this installation's migrations contain ``revision``."""
    try:
        return _script().get_revision(revision) is not None
    except CommandError:
        return False


def unknown_revision_message(where: str, revision: str) -> str:
    return (
        f"database {where} is at revision {revision}, which this WheelSim does not know "
        f"(written by a newer version?): use that version, or a new database and "
        f"{UPGRADE_HINT}"
    )


def check_schema(engine: Engine) -> None:
    """Raise :class:`SchemaOutOfDate` unless the database is at :func:`head_revision`."""
    where = engine.url.render_as_string(hide_password=True)
    head = head_revision()
    current = current_revision(engine)
    if current == head:
        return
    if current is None:
        tables = set(inspect(engine).get_table_names()) - {"alembic_version"}
        if tables & set(Base.metadata.tables):
            raise SchemaOutOfDate(
                f"database {where} has tables but no migration history (not created by "
                f"`wheelsim db upgrade`): move it aside, then {UPGRADE_HINT}"
            )
        raise SchemaOutOfDate(f"database {where} has no schema yet: {UPGRADE_HINT}")
    if not is_known_revision(current):
        raise SchemaOutOfDate(unknown_revision_message(where, current))
    raise SchemaOutOfDate(
        f"database {where} is at revision {current}, head is {head}: {UPGRADE_HINT}"
    )
