"""Engines from a URL at run time, and the transaction scopes every store function uses.

SQLite gets the settings measured to matter (see DESIGN.md): WAL so readers never block the writer,
synchronous=NORMAL (durable at checkpoints, no fsync per commit), a 30 s busy timeout so concurrent
collectors queue instead of failing, and foreign keys on. Write transactions on SQLite start with
BEGIN IMMEDIATE: the write lock is taken up front, so a read-then-write transaction cannot fail halfway
with "database is locked" when another process committed in between.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from sqlalchemy import Connection, Engine, create_engine, event
from sqlalchemy.engine import make_url

#: Seconds a connection waits for another writer's lock before failing.
BUSY_TIMEOUT_S = 30.0
#: SQLite page cache per connection [KiB] and memory-map window [bytes].
CACHE_KIB = 65536
MMAP_BYTES = 1 << 30
_WRITE_OPTION = "cbfsac_write"


def sqlite_file(url: str) -> Path | None:
    """The database file of a file-backed SQLite URL, else None (in-memory or another backend)."""
    parsed = make_url(url)
    if parsed.get_backend_name() != "sqlite" or parsed.database in (None, "", ":memory:"):
        return None
    if parsed.database.startswith("file:"):  # URI filenames: leave them to SQLite
        return None
    return Path(parsed.database)


def make_engine(url: str, **kwargs: Any) -> Engine:
    """An Engine for any SQLAlchemy URL; SQLite files get WAL, NORMAL sync, busy timeout, foreign keys.

    Creates the parent directory of a SQLite file (SQLite itself creates the file on first connect).
    Extra keyword arguments go to `sqlalchemy.create_engine`.
    """
    path = sqlite_file(url)
    if make_url(url).get_backend_name() != "sqlite":
        return create_engine(url, **kwargs)
    if path is not None:
        path.expanduser().parent.mkdir(parents=True, exist_ok=True)
    connect_args = {"timeout": BUSY_TIMEOUT_S, **kwargs.pop("connect_args", {})}
    engine = create_engine(url, connect_args=connect_args, **kwargs)
    event.listen(engine, "connect", _sqlite_on_connect)
    event.listen(engine, "begin", _sqlite_on_begin)
    return engine


def _sqlite_on_connect(dbapi_connection: Any, _record: Any) -> None:
    """Per-connection pragmas; also hands transaction control to SQLAlchemy (see `_sqlite_on_begin`)."""
    # pysqlite's own implicit BEGIN is deferred and skips DDL; turning it off lets us emit BEGIN ourselves.
    dbapi_connection.isolation_level = None
    cursor = dbapi_connection.cursor()
    try:
        cursor.execute(f"PRAGMA busy_timeout = {int(BUSY_TIMEOUT_S * 1000)}")
        cursor.execute("PRAGMA journal_mode = WAL")
        cursor.execute("PRAGMA synchronous = NORMAL")
        cursor.execute("PRAGMA foreign_keys = ON")
        # Replay sampling reads random pages of a large table: a bigger page cache and memory-mapped reads
        # keep those lookups off the read() syscall path (limits, not allocations).
        cursor.execute(f"PRAGMA cache_size = -{CACHE_KIB}")
        cursor.execute(f"PRAGMA mmap_size = {MMAP_BYTES}")
    finally:
        cursor.close()


def _sqlite_on_begin(conn: Connection) -> None:
    """BEGIN IMMEDIATE for write scopes (lock taken up front), a plain deferred BEGIN for readers."""
    immediate = conn.get_execution_options().get(_WRITE_OPTION, False)
    conn.exec_driver_sql("BEGIN IMMEDIATE" if immediate else "BEGIN")


@contextmanager
def write_scope(engine: Engine) -> Iterator[Connection]:
    """A connection inside one write transaction: commits on exit, rolls back on any exception."""
    with engine.connect() as conn:
        conn = conn.execution_options(**{_WRITE_OPTION: True})
        with conn.begin():
            yield conn


@contextmanager
def read_scope(engine: Engine) -> Iterator[Connection]:
    """A connection inside one read transaction: one consistent snapshot of the store."""
    with engine.connect() as conn, conn.begin():
        yield conn


def display_url(engine_or_url: Engine | str) -> str:
    """The URL with any password masked, for messages."""
    url = engine_or_url.url if isinstance(engine_or_url, Engine) else make_url(engine_or_url)
    return url.render_as_string(hide_password=True)
