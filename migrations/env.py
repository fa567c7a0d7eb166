"""Alembic environment: runs WheelSim's migrations against one database.

The database comes from the caller, never from this file: :mod:`app.db.migrate` passes an
open connection in ``config.attributes["connection"]``; the ``alembic`` command line (the
developers' ``alembic.ini``) passes ``sqlalchemy.url`` or ``-x db=URL``, and without
either uses the app's own settings (``WHEELSIM_DB_URL`` / ``WHEELSIM_DATA_DIR``).

On SQLite, foreign keys are switched off while migrations run and checked afterwards: a
batch migration rebuilds a table by copy, drop and rename, and with foreign keys on the
drop would cascade into every child table (``ON DELETE CASCADE`` / ``SET NULL``).
"""

from __future__ import annotations

from logging.config import fileConfig
from typing import Any

from alembic import context
from alembic.autogenerate.api import AutogenContext
from sqlalchemy.engine import Connection

from app.db.engine import make_engine
from app.db.models import Base, UTCDateTime

config = context.config

if config.config_file_name is not None:
    fileConfig(config.config_file_name, disable_existing_loggers=False)

target_metadata = Base.metadata


def _database_url() -> str:
    url = context.get_x_argument(as_dictionary=True).get("db") or config.get_main_option(
        "sqlalchemy.url"
    )
    if url:
        return url
    from app.settings import Settings

    return Settings().database_url


def _render_item(type_: str, obj: Any, autogen_context: AutogenContext) -> str | bool:
    # Migrations stay importable on their own: UTCDateTime only converts values in
    # Python, the column in the database is a plain timezone-aware DATETIME.
    if type_ == "type" and isinstance(obj, UTCDateTime):
        return "sa.DateTime(timezone=True)"
    return False


def _configure(**kwargs: Any) -> None:
    context.configure(
        target_metadata=target_metadata,
        compare_type=True,
        # Always batch: the default database is SQLite, which has almost no ALTER TABLE;
        # on other databases batch operations run as plain ALTERs.
        render_as_batch=True,
        render_item=_render_item,
        **kwargs,
    )


def run_migrations_offline() -> None:
    _configure(url=_database_url(), literal_binds=True, dialect_opts={"paramstyle": "named"})
    with context.begin_transaction():
        context.run_migrations()


def _run_on(connection: Connection) -> None:
    sqlite = connection.dialect.name == "sqlite"
    if sqlite:
        # A no-op inside a transaction: set it, then end SQLAlchemy's autobegun transaction
        # so that Alembic sees no outer transaction and commits each migration itself.
        connection.exec_driver_sql("PRAGMA foreign_keys=OFF")
        connection.commit()
    try:
        _configure(connection=connection)
        with context.begin_transaction():
            context.run_migrations()
        if sqlite:
            broken = connection.exec_driver_sql("PRAGMA foreign_key_check").fetchall()
            if broken:
                raise RuntimeError(f"migration left rows with broken foreign keys: {broken[:5]}")
    finally:
        if sqlite:
            connection.exec_driver_sql("PRAGMA foreign_keys=ON")
            connection.commit()


def run_migrations_online() -> None:
    connection = config.attributes.get("connection")
    if connection is not None:
        _run_on(connection)
        return
    engine = make_engine(_database_url())
    try:
        with engine.connect() as conn:
            _run_on(conn)
    finally:
        engine.dispose()


if context.is_offline_mode():
    run_migrations_offline()
else:
    run_migrations_online()
