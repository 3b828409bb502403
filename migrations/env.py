"""Alembic environment of the cbfsac experience store.

Runs on the connection the caller put in `config.attributes["connection"]` (cbfsac_cli.store.schema does),
else on an engine built from the `sqlalchemy.url` option. SQLite gets batch mode: ALTER TABLE there cannot
change or drop most things, so Alembic rebuilds the table instead. Note for future revisions: SQLite cannot
toggle foreign keys inside a transaction, so a batch rebuild must not rely on PRAGMA foreign_keys = OFF.
"""

from __future__ import annotations

from alembic import context
from sqlalchemy import Connection

from cbfsac_cli.store.engine import make_engine
from cbfsac_cli.store.models import Base

config = context.config
target_metadata = Base.metadata


def _configure_and_run(connection: Connection) -> None:
    """Run the pending migrations on one connection (inside its transaction when it has one)."""
    context.configure(
        connection=connection,
        target_metadata=target_metadata,
        render_as_batch=connection.dialect.name == "sqlite",
        compare_type=True,
    )
    with context.begin_transaction():
        context.run_migrations()


def run_migrations_offline() -> None:
    """Emit SQL to stdout (`--sql` mode) without a database."""
    url = config.get_main_option("sqlalchemy.url")
    context.configure(
        url=url,
        target_metadata=target_metadata,
        literal_binds=True,
        render_as_batch=bool(url and url.startswith("sqlite")),
    )
    with context.begin_transaction():
        context.run_migrations()


def run_migrations_online() -> None:
    """Migrate through the caller's connection, or one of our own."""
    connection = config.attributes.get("connection")
    if connection is not None:
        _configure_and_run(connection)
        return
    url = config.get_main_option("sqlalchemy.url")
    if url is None:
        raise RuntimeError("alembic needs a connection in config.attributes or a sqlalchemy.url option")
    engine = make_engine(url)
    try:
        with engine.begin() as conn:
            _configure_and_run(conn)
    finally:
        engine.dispose()


if context.is_offline_mode():
    run_migrations_offline()
else:
    run_migrations_online()
