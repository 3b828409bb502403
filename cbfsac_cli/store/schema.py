"""Schema versions: Alembic driven from code (no alembic.ini on disk) and the check every command runs.

Policy for opening a store (`open_store`): a store at the head revision opens; an EMPTY store (no tables
at all, e.g. a brand-new SQLite file) is created at head only when the caller writes (`create=True`);
a store at any other revision is never migrated implicitly, because a migration of shared data should be
a deliberate `cbfsac db upgrade`.
"""

from __future__ import annotations

import importlib.resources
from pathlib import Path

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import Engine, inspect

from cbfsac_cli.errors import SchemaError
from cbfsac_cli.store.engine import display_url, make_engine, sqlite_file, write_scope

_UPGRADE_HINT = "run `cbfsac db upgrade`"
_VERSION_TABLE = "alembic_version"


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


def current_revision(engine: Engine) -> str | None:
    """The store's revision, None when it was never upgraded."""
    with engine.connect() as conn:
        return MigrationContext.configure(conn).get_current_revision()


def upgrade(engine: Engine, revision: str = "head") -> tuple[str | None, str | None]:
    """Migrate the store to `revision` in one transaction; returns (revision before, revision after)."""
    before = current_revision(engine)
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


def is_empty(engine: Engine) -> bool:
    """True when the store holds no table but Alembic's own (brand-new, or downgraded to base)."""
    with engine.connect() as conn:
        tables = set(inspect(conn).get_table_names()) - {_VERSION_TABLE}
        return not tables and MigrationContext.configure(conn).get_current_revision() is None


def check_at_head(engine: Engine) -> None:
    """Raise SchemaError, naming `cbfsac db upgrade`, unless the store is at the code's head revision."""
    current, head = current_revision(engine), head_revision()
    if current == head:
        return
    where = display_url(engine)
    if current is None:
        raise SchemaError(f"store {where} is empty: {_UPGRADE_HINT}")
    raise SchemaError(f"store {where} is at revision {current}, the code needs {head}: {_UPGRADE_HINT}")


def open_store(url: str, *, create: bool = False) -> Engine:
    """An engine on a store at head. `create=True` (commands that write) creates an empty store at head.

    Raises SchemaError for a missing SQLite file (without creating it) or any store not at head.
    """
    path = sqlite_file(url)
    if not create and path is not None and not path.expanduser().exists():
        raise SchemaError(f"store {display_url(url)} does not exist: {_UPGRADE_HINT}")
    engine = make_engine(url)
    if create and is_empty(engine):
        upgrade(engine)
    check_at_head(engine)
    return engine
