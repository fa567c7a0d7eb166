"""Alembic owns the schema: upgrading an empty database yields exactly the models.

Each test gets its own SQLite file. "Behind head" needs a second revision, so one test
copies ``migrations/`` and adds a ``0002`` that rebuilds ``users`` in batch mode (copy,
drop, rename) — which also shows that a rebuild keeps the rows that reference it.
"""

from __future__ import annotations

import datetime as dt
import json
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import sqlalchemy as sa
from sqlalchemy import Engine, inspect

from app.cli.main import main
from app.db import migrate
from app.db.engine import make_engine
from app.db.migrate import SchemaOutOfDate
from app.db.models import Base, LoginSession, Scenario, User

HEAD = "0001"

REVISION_0002 = """
import sqlalchemy as sa
from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("users", recreate="always") as batch_op:
        batch_op.add_column(sa.Column("nickname", sa.String(32), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("users", recreate="always") as batch_op:
        batch_op.drop_column("nickname")
"""


@pytest.fixture
def url(tmp_path: Path) -> str:
    return f"sqlite:///{tmp_path / 'clinic.db'}"


@pytest.fixture
def engine(url: str) -> Iterator[Engine]:
    eng = make_engine(url)
    yield eng
    eng.dispose()


@pytest.fixture
def two_revisions(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A copy of ``migrations/`` with a ``0002`` on top, made the one migrate.py uses."""
    scripts = tmp_path / "migrations"
    shutil.copytree(migrate.MIGRATIONS_DIR, scripts, ignore=shutil.ignore_patterns("__pycache__"))
    (scripts / "versions" / "0002_nickname.py").write_text(REVISION_0002)
    monkeypatch.setattr(migrate, "MIGRATIONS_DIR", scripts)
    return scripts


def _columns(engine: Engine, table: str) -> dict[str, bool]:
    return {c["name"]: c["nullable"] for c in inspect(engine).get_columns(table)}


def _indexes(engine: Engine, table: str) -> set[tuple[str | None, tuple[Any, ...], bool]]:
    return {
        (ix["name"], tuple(ix["column_names"]), bool(ix["unique"]))
        for ix in inspect(engine).get_indexes(table)
    }


def _foreign_keys(engine: Engine, table: str) -> set[tuple[tuple[str, ...], str, str | None]]:
    return {
        (tuple(fk["constrained_columns"]), fk["referred_table"], fk["options"].get("ondelete"))
        for fk in inspect(engine).get_foreign_keys(table)
    }


# -- the schema --------------------------------------------------------------------------


def test_head_is_the_initial_revision() -> None:
    assert migrate.head_revision() == HEAD


def test_upgrade_of_an_empty_database_yields_exactly_the_models(url: str, engine: Engine) -> None:
    migrate.upgrade(url)

    assert migrate.current_revision(engine) == HEAD
    assert migrate.schema_diff(engine) == []
    # Spelled out as well, so a model that gains a column, an index or a foreign key
    # fails here even if the autogenerate comparison were misconfigured.
    assert set(inspect(engine).get_table_names()) == set(Base.metadata.tables) | {"alembic_version"}
    assert len(Base.metadata.tables) == 10
    for name, table in Base.metadata.tables.items():
        assert _columns(engine, name) == {c.name: c.nullable for c in table.columns}, name
        expected_indexes = {
            (ix.name, tuple(c.name for c in ix.columns), bool(ix.unique)) for ix in table.indexes
        }
        assert _indexes(engine, name) == expected_indexes, name
        expected_fks = {
            (
                tuple(c.name for c in fk.columns),
                fk.referred_table.name,
                fk.ondelete,
            )
            for fk in table.foreign_key_constraints
        }
        assert _foreign_keys(engine, name) == expected_fks, name
        expected_unique = {
            tuple(c.name for c in u.columns)
            for u in table.constraints
            if isinstance(u, sa.UniqueConstraint)
        }
        reflected_unique = {
            tuple(u["column_names"]) for u in inspect(engine).get_unique_constraints(name)
        }
        assert reflected_unique == expected_unique, name
        assert inspect(engine).get_pk_constraint(name)["constrained_columns"] == ["id"]


def test_times_come_back_utc_aware_after_upgrade(url: str, engine: Engine) -> None:
    migrate.upgrade(url)
    with engine.begin() as conn:
        conn.execute(sa.insert(User).values(username="ada", role="admin", password_hash="x"))
        created = conn.execute(sa.select(User.created_at)).scalar_one()
    assert created.utcoffset() == dt.timedelta(0)


def test_foreign_keys_are_enforced_after_upgrade(url: str, engine: Engine) -> None:
    migrate.upgrade(url)
    with engine.connect() as conn:
        assert conn.exec_driver_sql("PRAGMA foreign_keys").scalar() == 1
        with pytest.raises(sa.exc.IntegrityError):
            conn.execute(
                sa.insert(LoginSession).values(token_sha256="t", csrf_token="c", user_id=42)
            )


def test_downgrade_to_base_then_upgrade_again(url: str, engine: Engine) -> None:
    migrate.upgrade(url)
    migrate.downgrade(url, "base")
    assert migrate.current_revision(engine) is None
    assert set(inspect(engine).get_table_names()) == {"alembic_version"}
    with pytest.raises(SchemaOutOfDate):
        migrate.check_schema(engine)

    migrate.upgrade(url)
    assert migrate.current_revision(engine) == HEAD
    assert migrate.schema_diff(engine) == []
    migrate.check_schema(engine)


def test_upgrade_uses_only_the_url_it_is_given(
    url: str, engine: Engine, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    default_dir = tmp_path / "default-data"
    monkeypatch.setenv("WHEELSIM_DATA_DIR", str(default_dir))
    monkeypatch.delenv("WHEELSIM_DB_URL", raising=False)
    monkeypatch.chdir(tmp_path)  # and not the working directory's alembic.ini either
    migrate.upgrade(url)
    assert migrate.current_revision(engine) == HEAD
    assert not default_dir.exists()


# -- the start-up check ------------------------------------------------------------------


def test_check_schema_refuses_an_empty_database(engine: Engine) -> None:
    with pytest.raises(SchemaOutOfDate, match=r"no schema yet: run `wheelsim db upgrade`"):
        migrate.check_schema(engine)


def test_check_schema_refuses_tables_made_without_alembic(engine: Engine) -> None:
    Base.metadata.create_all(engine)
    with pytest.raises(SchemaOutOfDate, match=r"no migration history"):
        migrate.check_schema(engine)


def test_check_schema_refuses_an_unknown_revision(url: str, engine: Engine) -> None:
    migrate.upgrade(url)
    with engine.begin() as conn:
        conn.exec_driver_sql("UPDATE alembic_version SET version_num = 'ffff9999'")
    with pytest.raises(SchemaOutOfDate, match=r"revision ffff9999, which this WheelSim does not"):
        migrate.check_schema(engine)


def test_cli_upgrade_of_a_newer_schema_explains_it(
    url: str, engine: Engine, capsys: pytest.CaptureFixture[str]
) -> None:
    migrate.upgrade(url)
    with engine.begin() as conn:
        conn.exec_driver_sql("UPDATE alembic_version SET version_num = 'ffff9999'")
    assert main(["db", "upgrade", "--db", url]) == 2
    err = capsys.readouterr().err
    assert "at revision ffff9999, which this WheelSim does not know" in err
    assert "Can't locate" not in err and err.count("\n") == 1


def test_check_schema_passes_at_head(url: str, engine: Engine) -> None:
    migrate.upgrade(url)
    migrate.check_schema(engine)


@pytest.mark.usefixtures("two_revisions")
def test_check_schema_refuses_an_older_revision_until_upgraded(url: str, engine: Engine) -> None:
    migrate.upgrade(url, "0001")
    assert migrate.head_revision() == "0002"
    with pytest.raises(
        SchemaOutOfDate, match=r"at revision 0001, head is 0002: run `wheelsim db upgrade`"
    ):
        migrate.check_schema(engine)

    migrate.upgrade(url)
    migrate.check_schema(engine)
    assert "nickname" in _columns(engine, "users")


@pytest.mark.usefixtures("two_revisions")
def test_rebuilding_a_parent_table_keeps_the_rows_that_reference_it(
    url: str, engine: Engine
) -> None:
    # A batch rebuild drops `users`; with foreign keys on, SQLite would cascade that drop
    # into login_sessions (ON DELETE CASCADE) and scenarios (SET NULL).
    migrate.upgrade(url, "0001")
    with engine.begin() as conn:
        user_id = conn.execute(
            sa.insert(User)
            .values(username="ada", role="admin", password_hash="x")
            .returning(User.id)
        ).scalar_one()
        conn.execute(
            sa.insert(LoginSession).values(token_sha256="t", csrf_token="c", user_id=user_id)
        )
        conn.execute(sa.insert(Scenario).values(name="ramp", document={}, created_by_id=user_id))

    migrate.upgrade(url)
    migrate.downgrade(url, "0001")

    with engine.connect() as conn:
        assert conn.execute(sa.select(LoginSession.user_id)).scalars().all() == [user_id]
        assert conn.execute(sa.select(Scenario.created_by_id)).scalar_one() == user_id
        assert conn.exec_driver_sql("PRAGMA foreign_keys").scalar() == 1


def test_missing_migrations_directory_is_one_clear_error(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, url: str, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(migrate, "MIGRATIONS_DIR", tmp_path / "nowhere")
    with pytest.raises(migrate.MigrationsMissing, match=r"migrations not found at .*nowhere"):
        migrate.head_revision()
    assert main(["db", "upgrade", "--db", url]) == 2
    assert "migrations not found" in capsys.readouterr().err


# -- the command line --------------------------------------------------------------------


def test_cli_check_fails_on_a_fresh_database_until_upgraded(
    url: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["db", "check", "--db", url]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert "run `wheelsim db upgrade`" in err
    assert not (tmp_path / "clinic.db").exists()  # check never creates the database

    assert main(["db", "upgrade", "--db", url]) == 0
    assert "upgraded from empty to head 0001" in capsys.readouterr().out
    assert main(["db", "check", "--db", url]) == 0
    assert main(["db", "upgrade", "--db", url]) == 0
    assert "already at head 0001" in capsys.readouterr().out


def test_cli_check_fails_on_an_empty_database_file(
    engine: Engine, url: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with engine.connect():
        pass  # creates the file
    assert main(["db", "check", "--db", url]) == 2
    assert "no schema yet" in capsys.readouterr().err


def test_cli_current_json(url: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["db", "current", "--db", url, "--json"]) == 0
    before = json.loads(capsys.readouterr().out)
    assert before == {
        "database": url,
        "exists": False,
        "current": None,
        "head": HEAD,
        "up_to_date": False,
    }
    assert main(["db", "upgrade", "--db", url]) == 0
    capsys.readouterr()
    assert main(["db", "current", "--db", url, "--json"]) == 0
    after = json.loads(capsys.readouterr().out)
    assert after["current"] == HEAD
    assert after["up_to_date"] is True


def test_cli_db_defaults_to_the_settings_database(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setenv("WHEELSIM_DATA_DIR", str(tmp_path / "data"))
    monkeypatch.delenv("WHEELSIM_DB_URL", raising=False)
    assert main(["db", "upgrade"]) == 0
    assert (tmp_path / "data" / "wheelsim.db").is_file()
    capsys.readouterr()
    monkeypatch.setenv("WHEELSIM_DB_URL", f"sqlite:///{tmp_path / 'other.db'}")
    assert main(["db", "check"]) == 2
    assert "other.db" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("db", "message"),
    [
        ("not a url", "not a database URL"),
        ("nosuchdialect://x", "Can't load plugin"),
    ],
)
def test_cli_bad_url_is_one_line(db: str, message: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["db", "check", "--db", db]) == 2
    err = capsys.readouterr().err
    assert message in err
    assert err.count("\n") == 1


def test_constraint_names_follow_the_naming_convention(url: str, engine: Engine) -> None:
    """Named constraints, as the models name them: a later migration can drop one."""
    migrate.upgrade(url)
    insp = inspect(engine)
    for name, table in Base.metadata.tables.items():
        unique = {c.name for c in table.constraints if isinstance(c, sa.UniqueConstraint)}
        assert {u["name"] for u in insp.get_unique_constraints(name)} == unique, name
        fks = {c.name for c in table.foreign_key_constraints}
        assert {f["name"] for f in insp.get_foreign_keys(name)} == fks, name
        assert all(n and not str(n).startswith("_") for n in unique | fks), name
    assert "uq_users_username" in {u["name"] for u in insp.get_unique_constraints("users")}
