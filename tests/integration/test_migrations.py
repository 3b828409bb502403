"""Alembic migrations of the experience store: upgrade from empty, models == head, the schema check."""

from __future__ import annotations

from pathlib import Path

import pytest
from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from sqlalchemy import inspect

from cbfsac_cli.errors import SchemaError, UsageError
from cbfsac_cli.store import check_at_head, current_revision, head_revision, make_engine, open_store, upgrade
from cbfsac_cli.store.models import Base
from cbfsac_cli.store.schema import alembic_config, downgrade, is_empty, migrations_dir


@pytest.fixture
def url(tmp_path: Path) -> str:
    (tmp_path / "nested").mkdir()  # the store's folder must exist: cbfsac creates the file, never directories
    return f"sqlite:///{tmp_path / 'nested' / 'store.db'}"


@pytest.fixture(params=["sqlite", "postgresql"])
def any_url(request: pytest.FixtureRequest, url: str) -> str:
    """A new store on each backend: a SQLite file, a database of the session's throwaway PostgreSQL server."""
    return url if request.param == "sqlite" else request.getfixturevalue("pg_url")


def test_upgrade_from_empty_reaches_head_and_creates_every_table(any_url: str) -> None:
    engine = make_engine(any_url)
    assert current_revision(engine) is None
    before, after = upgrade(engine)
    assert (before, after) == (None, head_revision())
    tables = set(inspect(engine).get_table_names())
    assert set(Base.metadata.tables) <= tables
    check_at_head(engine)  # does not raise


def test_models_match_head_revision(any_url: str) -> None:
    engine = make_engine(any_url)
    upgrade(engine)
    with engine.connect() as conn:
        context = MigrationContext.configure(conn, opts={"compare_type": True})
        diffs = compare_metadata(context, Base.metadata)
    assert diffs == []


def test_check_at_head_on_empty_store_names_the_upgrade_command(any_url: str) -> None:
    engine = make_engine(any_url)
    with pytest.raises(SchemaError, match=r"is empty: run `cbfsac db upgrade`") as raised:
        check_at_head(engine)
    assert raised.value.exit_code == 3


def test_check_at_head_on_old_revision_names_both_revisions(any_url: str) -> None:
    engine = make_engine(any_url)
    upgrade(engine)
    downgrade(engine, "0001")  # a real older revision: `db upgrade` migrates it (an unknown one it cannot)
    message = rf"at revision 0001, the code needs {head_revision()}: run `cbfsac db upgrade`"
    with pytest.raises(SchemaError, match=message):
        check_at_head(engine)
    with pytest.raises(SchemaError, match="cbfsac db upgrade"):
        open_store(any_url, create=True)  # an old store is never migrated implicitly


def test_downgrade_to_base_then_upgrade_again(any_url: str) -> None:
    engine = make_engine(any_url)
    upgrade(engine)
    downgrade(engine, "base")
    assert current_revision(engine) is None
    assert set(inspect(engine).get_table_names()) == {"alembic_version"}
    assert is_empty(engine)
    assert upgrade(engine) == (None, head_revision())


def test_open_store_read_only_does_not_create_a_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "missing.db"
    with pytest.raises(SchemaError, match="does not exist: run `cbfsac db upgrade`"):
        open_store(f"sqlite:///{path}")
    assert not path.exists()


def test_open_store_create_builds_a_new_store_at_head(url: str) -> None:
    engine = open_store(url, create=True)
    assert current_revision(engine) == head_revision()
    assert Path(url.removeprefix("sqlite:///")).is_file()
    open_store(url)  # now opens read-only without complaint


def test_sqlite_connections_get_wal_normal_sync_busy_timeout_foreign_keys(url: str) -> None:
    engine = make_engine(url)
    with engine.connect() as conn:
        pragma = {name: conn.exec_driver_sql(f"PRAGMA {name}").scalar() for name in
                  ("journal_mode", "synchronous", "busy_timeout", "foreign_keys")}
    assert pragma == {"journal_mode": "wal", "synchronous": 1, "busy_timeout": 30000, "foreign_keys": 1}


def test_migrations_dir_holds_env_and_the_initial_revision() -> None:
    folder = migrations_dir()
    assert (folder / "env.py").is_file()
    assert (folder / "versions" / "0001_initial.py").is_file()


def test_engine_from_url_is_lazy_and_needs_no_file_at_import(tmp_path: Path) -> None:
    make_engine(f"sqlite:///{tmp_path / 'lazy.db'}")
    assert not (tmp_path / "lazy.db").exists()  # the file only on first connect


def test_engine_never_creates_the_directory_of_a_mistyped_path(tmp_path: Path) -> None:
    with pytest.raises(UsageError, match=rf"directory {tmp_path / 'a' / 'b'} does not exist") as raised:
        make_engine(f"sqlite:///{tmp_path / 'a' / 'b' / 'lazy.db'}")
    assert raised.value.exit_code == 2
    assert not (tmp_path / "a").exists()


def test_migrations_dir_prefers_the_wheel_package(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "env.py").write_text("")
    monkeypatch.setattr("importlib.resources.files", lambda name: tmp_path)
    assert migrations_dir() == tmp_path


def test_head_renders_for_postgresql_offline(capsys: pytest.CaptureFixture[str]) -> None:
    command.upgrade(alembic_config("postgresql://user@localhost/cbfsac"), "head", sql=True)
    sql = capsys.readouterr().out
    assert "CREATE TABLE transitions" in sql and "id BIGSERIAL NOT NULL" in sql
    assert "weights BYTEA NOT NULL" in sql and "config JSON NOT NULL" in sql
    assert "theta FLOAT NOT NULL" in sql and "done BOOLEAN NOT NULL" in sql
