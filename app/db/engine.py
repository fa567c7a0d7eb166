"""The database engine and session factory.

SQLite gets WAL (readers never wait for the recorder's writes), foreign keys on (SQLite
leaves them off by default), ``synchronous=NORMAL`` (safe with WAL: a crash can lose the
last commits but never corrupts the file) and a busy timeout so concurrent writers wait
instead of failing. Any other SQLAlchemy URL (PostgreSQL) is used as given.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from sqlalchemy import Engine, create_engine, event
from sqlalchemy.engine import make_url
from sqlalchemy.orm import Session, sessionmaker

THREADPOOL_TOKENS = 24
"""Worker threads for sync routes (anyio's default is 40): fewer threads contend less for
the GIL with the recorder and the engine heartbeat, and the pool below covers them."""
POOL_SIZE = 2 * THREADPOOL_TOKENS
POOL_OVERFLOW = 16


def _sqlite_pragmas(dbapi_conn: Any, _record: Any) -> None:
    cur = dbapi_conn.cursor()
    cur.execute("PRAGMA journal_mode=WAL")
    cur.execute("PRAGMA foreign_keys=ON")
    cur.execute("PRAGMA synchronous=NORMAL")
    cur.execute("PRAGMA busy_timeout=10000")
    cur.close()


def make_engine(url: str) -> Engine:
    parsed = make_url(url)
    if parsed.get_backend_name() == "sqlite":
        if parsed.database and parsed.database != ":memory:":
            Path(parsed.database).parent.mkdir(parents=True, exist_ok=True)
        # A connection per worker thread: FastAPI runs sync routes on anyio's pool (limited
        # to THREADPOOL_TOKENS by the app) and may validate a response in a second call
        # while the route's session still holds its connection; the default pool (5 + 10)
        # ran dry under 50 clients and requests waited 30 s for a connection.
        engine = create_engine(
            url,
            connect_args={"check_same_thread": False},
            pool_size=POOL_SIZE,
            max_overflow=POOL_OVERFLOW,
        )
        event.listen(engine, "connect", _sqlite_pragmas)
        return engine
    return create_engine(url, pool_pre_ping=True)


def make_session_factory(engine: Engine) -> sessionmaker[Session]:
    return sessionmaker(engine, expire_on_commit=False)
