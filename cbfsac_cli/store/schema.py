"""Schema versions: Alembic driven from code (no alembic.ini on disk) and the check every command runs.

Policy for opening a store (`open_store`): a store at the head revision opens; an EMPTY store (no tables
at all, e.g. a brand-new SQLite file) is created at head only when the caller writes (`create=True`);
a store at any other revision is never migrated implicitly, because a migration of shared data should be
a deliberate `cbfsac db upgrade`. Two stores `db upgrade` cannot migrate are named as such: one at a
revision this code does not know (a newer cbfsac wrote it), and one with cbfsac's tables but no version row
(`stamp` records the revision its tables match).
"""

from __future__ import annotations

import importlib.resources
from functools import cache
from pathlib import Path

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import Engine, inspect

from cbfsac_cli import __version__
from cbfsac_cli.errors import SchemaError, UsageError
from cbfsac_cli.store.engine import display_url, make_engine, sqlite_file, user_errors, write_scope
from cbfsac_cli.store.models import Base

_UPGRADE_HINT = "run `cbfsac db upgrade`"
_VERSION_TABLE = "alembic_version"
Tables = dict[str, frozenset[str]]


def migrations_dir() -> Path:
    """The Alembic script directory: the wheel's `cbfsac_cli.resources.migrations`, else the checkout's."""
    try:
        found = Path(str(importlib.resources.files("cbfsac_cli.resources.migrations")))
        if (found / "env.py").is_file():
            return found
    except (ModuleNotFoundError, TypeError):
        pass
    # Running from a checkout: migrations/ sits next to the cbfsac_cli package.
    return Path(__file__).resolve().parents[2] / "migrations"


def alembic_config(url: str | None = None) -> Config:
    """An Alembic Config built in memory; `url` is only needed when no connection is passed."""
    config = Config()
    config.set_main_option("script_location", str(migrations_dir()).replace("%", "%%"))
    if url is not None:
        config.set_main_option("sqlalchemy.url", url.replace("%", "%%"))
    return config


def head_revision() -> str:
    """The revision the code needs."""
    head = ScriptDirectory.from_config(alembic_config()).get_current_head()
    assert head is not None, "migrations/versions holds no revision"
    return head


def known_revisions() -> list[str]:
    """Every revision this code ships, oldest first."""
    script = ScriptDirectory.from_config(alembic_config())
    return [rev.revision for rev in reversed(list(script.walk_revisions()))]


def current_revision(engine: Engine) -> str | None:
    """The store's revision, None when it was never upgraded."""
    with engine.connect() as conn:
        return MigrationContext.configure(conn).get_current_revision()


def upgrade(engine: Engine, revision: str = "head") -> tuple[str | None, str | None]:
    """Migrate the store to `revision` in one transaction; returns (revision before, revision after).

    Raises SchemaError, saying what to do instead, for a store no migration applies to (see `check_migratable`).
    """
    before = current_revision(engine)
    check_migratable(engine, before)
    config = alembic_config(display_url(engine))
    with write_scope(engine) as conn:
        config.attributes["connection"] = conn
        command.upgrade(config, revision)
    return before, current_revision(engine)


def downgrade(engine: Engine, revision: str) -> None:
    """Migrate the store down to `revision` ("base" drops everything); for tests and recovery."""
    config = alembic_config(display_url(engine))
    with write_scope(engine) as conn:
        config.attributes["connection"] = conn
        command.downgrade(config, revision)


def stamp(engine: Engine, revision: str) -> None:
    """Record `revision` as the store's schema version without migrating: the recovery of a store that lost its
    version row. Refuses a store that has one, an unknown revision and tables that do not match it."""
    if revision not in known_revisions():
        raise UsageError(f"unknown revision {revision!r}; this cbfsac knows {', '.join(known_revisions())}")
    where = display_url(engine)
    current = current_revision(engine)
    if current is not None:
        raise UsageError(f"store {where} is at revision {current} already: stamp is only for a store that lost "
                         "its version row")
    matching = matching_revisions(engine)
    if revision not in matching:
        found = f"they match {', '.join(matching)}" if matching else "they match no revision of this cbfsac"
        raise UsageError(f"the tables of store {where} are not those of revision {revision} ({found})")
    config = alembic_config(where)
    with write_scope(engine) as conn:
        config.attributes["connection"] = conn
        command.stamp(config, revision)


def _store_tables(engine: Engine) -> Tables:
    """Table -> column names of the store, for the tables any cbfsac revision has (others are not ours)."""
    ours = set(Base.metadata.tables).union(*(_revision_tables(rev) for rev in known_revisions()))
    with engine.connect() as conn:
        inspector = inspect(conn)
        return {t: frozenset(c["name"] for c in inspector.get_columns(t))
                for t in inspector.get_table_names() if t in ours}


@cache
def _revision_tables(revision: str) -> Tables:
    """Table -> column names a store at `revision` has (built once in an in-memory SQLite database)."""
    scratch = make_engine("sqlite://")
    try:
        upgrade(scratch, revision)
        with scratch.connect() as conn:
            inspector = inspect(conn)
            return {t: frozenset(c["name"] for c in inspector.get_columns(t))
                    for t in inspector.get_table_names() if t != _VERSION_TABLE}
    finally:
        scratch.dispose()


def matching_revisions(engine: Engine) -> list[str]:
    """The revisions whose tables and columns are exactly the store's cbfsac tables."""
    tables = _store_tables(engine)
    return [rev for rev in known_revisions() if _revision_tables(rev) == tables]


def is_empty(engine: Engine) -> bool:
    """True when the store holds no table but Alembic's own (brand-new, or downgraded to base)."""
    with engine.connect() as conn:
        tables = set(inspect(conn).get_table_names()) - {_VERSION_TABLE}
        return not tables and MigrationContext.configure(conn).get_current_revision() is None


def _has_cbfsac_tables(engine: Engine) -> bool:
    """Whether any table of the code's schema exists (the models are the head revision's tables)."""
    with engine.connect() as conn:
        names = set(inspect(conn).get_table_names())
    return bool(names & set(Base.metadata.tables))


def check_migratable(engine: Engine, current: str | None) -> None:
    """SchemaError, saying what the store is and what to do, when no migration applies: a revision this code does
    not know, or cbfsac tables without a version row (a migration from "empty" would fail on them)."""
    where = display_url(engine)
    if current is not None and current not in known_revisions():
        raise SchemaError(f"store {where} is at revision {current}, which this cbfsac ({__version__}, newest revision "
                          f"{head_revision()}) does not know: a newer cbfsac wrote it; use that version, or point --db "
                          "at another store")
    if current is None and _has_cbfsac_tables(engine):
        raise SchemaError(f"store {where} has cbfsac tables but no schema version (its {_VERSION_TABLE} row is "
                          f"missing), so it cannot be migrated: {_recovery(engine)}")


def _recovery(engine: Engine) -> str:
    """How to recover a store without a version row: stamp the revision its tables match, else a new store."""
    matching = matching_revisions(engine)
    if len(matching) != 1:
        return "its tables match no single revision of this cbfsac; point --db at a new store file"
    then = "" if matching[0] == head_revision() else ", then `cbfsac db upgrade`"
    return (f"its tables are those of revision {matching[0]}: `cbfsac db stamp {matching[0]}` records that{then}; "
            "or point --db at a new store file")


def check_at_head(engine: Engine) -> None:
    """Raise SchemaError, naming `cbfsac db upgrade` (or what else to do), unless the store is at head."""
    current, head = current_revision(engine), head_revision()
    if current == head:
        return
    check_migratable(engine, current)
    where = display_url(engine)
    if current is None:
        raise SchemaError(f"store {where} is empty: {_UPGRADE_HINT}")
    raise SchemaError(f"store {where} is at revision {current}, the code needs {head}: {_UPGRADE_HINT}")


def open_store(url: str, *, create: bool = False) -> Engine:
    """An engine on a store at head. `create=True` (commands that write) creates an empty store at head.

    Raises SchemaError for a missing SQLite file (without creating it) or any store not at head, UsageError for
    a bad URL or a SQLite file in a missing directory, StoreError when the store cannot be reached or read.
    """
    with user_errors(url):
        engine = make_engine(url)  # checks the URL, the driver and a SQLite file's directory; opens nothing
        path = sqlite_file(url)
        if not create and path is not None and not path.exists():
            raise SchemaError(f"store {display_url(url)} does not exist: {_UPGRADE_HINT}")
        if create and is_empty(engine):
            upgrade(engine)
        check_at_head(engine)
    return engine
