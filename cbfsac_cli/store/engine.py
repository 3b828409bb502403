"""Engines from a URL at run time, and the transaction scopes every store function uses.

SQLite gets the settings measured to matter (bench/store.py): WAL so readers never block the writer,
synchronous=NORMAL (durable at checkpoints, no fsync per commit), a 30 s busy timeout so concurrent
collectors queue instead of failing, and foreign keys on. Write transactions on SQLite start with
BEGIN IMMEDIATE: the write lock is taken up front, so a read-then-write transaction cannot fail halfway
with "database is locked" when another process committed in between.

PostgreSQL gets the same one-writer-at-a-time rule from a transaction-scoped advisory lock that every write
scope takes first: the store's read-then-write transactions (one learner per controller, a resumed run's
lease, an episode's step numbering) are atomic under READ COMMITTED as they are under SQLite's write lock,
and transition ids are drawn in commit order, so "the newest N_d ids" is the newest N_d tuples and a
watcher's bookmark (max id seen) never skips a tuple that commits later with a smaller id. Readers never
wait for it. Connecting gives up after PG_CONNECT_TIMEOUT_S instead of the TCP default (minutes).

A lost connection is not the end of a long command: PostgreSQL engines check a pooled connection before lending
it (pool_pre_ping), and the store functions a run calls again and again (an episode's or a version's write, the
run's bookkeeping, the learner's and the collectors' reads) are `retrying`: a transient failure (a server
restart or failover, an idle disconnect, a refused or reset connection) is retried with backoff for up to
CBFSAC_DB_RETRY_S seconds (RETRY_S by default), each attempt its own transaction, so a retry never writes twice;
beyond that the one-line error as before.
"""

from __future__ import annotations

import functools
import os
import re
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, ParamSpec, TypeVar

from sqlalchemy import Connection, Engine, create_engine, event
from sqlalchemy.engine import URL, make_url
from sqlalchemy.exc import ArgumentError, DatabaseError, DBAPIError, NoSuchModuleError, OperationalError

from cbfsac_cli.errors import CbfsacError, StoreError, UsageError

#: Seconds a connection waits for another writer's lock before failing.
BUSY_TIMEOUT_S = 30.0
#: SQLite page cache per connection [KiB] and memory-map window [bytes].
CACHE_KIB = 65536
MMAP_BYTES = 1 << 30
_WRITE_OPTION = "cbfsac_write"
#: [s] How long connecting to a PostgreSQL server may take before the store is reported unreachable.
PG_CONNECT_TIMEOUT_S = 10
#: The advisory lock key of the store's writers (any fixed 64-bit number; per database in PostgreSQL).
PG_WRITE_LOCK = 0x63626673_61630001
_URL_FORMS = "e.g. sqlite:///cbfsac.db (a file here), sqlite:////abs/path/store.db or postgresql://user@host/dbname"
#: The optional extra that installs the PostgreSQL driver SQLAlchemy uses for postgresql:// (pyproject.toml).
POSTGRES_EXTRA = "pip install 'cbfsac[postgres]'"
# user:password@ in a URL SQLAlchemy could not parse, so the password can still be masked in the message.
_PASSWORD = re.compile(r"(//[^/:@]*:)[^/@]*@")
#: [s] How long a store function retries through a lost connection (a `pg_ctl restart` takes ~1 s, a failover
#: tens); the environment variable CBFSAC_DB_RETRY_S overrides it (0: fail at once, as before).
RETRY_S = 60.0
RETRY_ENV = "CBFSAC_DB_RETRY_S"
#: Phrases of a driver message that mean the connection, not the statement, failed (libpq, psycopg).
_TRANSIENT = ("server closed the connection", "terminating connection", "connection refused",
              "the database system is starting up", "the database system is shutting down", "could not receive data",
              "could not send data", "connection timed out", "connection is closed", "no connection to the server",
              "connection reset", "the connection is lost", "consuming input failed", "server conn crashed",
              "the database system is in recovery mode", "cannot connect now")

_P = ParamSpec("_P")
_T = TypeVar("_T")


def retry_seconds() -> float:
    """The retry window [s]: CBFSAC_DB_RETRY_S when set to a number >= 0, else RETRY_S."""
    try:
        value = float(os.environ.get(RETRY_ENV, RETRY_S))
    except ValueError:
        return RETRY_S
    return value if value >= 0 else RETRY_S


def transient(exc: BaseException) -> bool:
    """Whether a store failure is a lost or refused connection that a new attempt may get past."""
    if not isinstance(exc, DBAPIError):
        return False
    if exc.connection_invalidated:
        return True
    text = str(exc.orig).lower() if isinstance(exc, OperationalError) else ""
    return any(phrase in text for phrase in _TRANSIENT)


def write_once(engine: Engine, write: Callable[[Connection, bool], _T]) -> _T:
    """write(conn, retried) in one write transaction, retrying through a lost connection (`retrying`); retried is
    True after a lost attempt, which may have committed before its connection went: `write` then looks for what
    it wrote and returns that instead of writing it twice."""
    attempts = 0

    @retrying
    def attempt() -> _T:
        nonlocal attempts
        attempts += 1
        with write_scope(engine) as conn:
            return write(conn, attempts > 1)

    return attempt()


def retrying(fn: Callable[_P, _T]) -> Callable[_P, _T]:
    """`fn` (a store function: each call its own transactions) retried with backoff (0.1 s doubling to 2 s) for
    up to retry_seconds() while it fails transiently (`transient`); then, or for any other failure, it raises."""

    @functools.wraps(fn)
    def call(*args: _P.args, **kwargs: _P.kwargs) -> _T:
        deadline = time.monotonic() + retry_seconds()
        delay = 0.1
        while True:
            try:
                return fn(*args, **kwargs)
            except DBAPIError as exc:
                if not transient(exc) or time.monotonic() + delay > deadline:
                    raise
            time.sleep(delay)
            delay = min(2.0 * delay, 2.0)

    return call


def _encoded_userinfo(url: str) -> str:
    """url with the '@' of its password percent-encoded where the user left them bare
    (postgresql://cbf:s3cr@t@host/db): a host never holds one, so the last '@' before the host ends the password.
    SQLAlchemy splits at the first, which put the password's tail into the host (and into messages)."""
    scheme, sep, rest = url.partition("://")
    netloc, slash, path = rest.partition("/")
    if not sep or netloc.count("@") < 2:
        return url
    userinfo, host = netloc.rsplit("@", 1)
    user, colon, password = userinfo.partition(":")
    return f"{scheme}://{user.replace('@', '%40')}{colon}{password.replace('@', '%40')}@{host}{slash}{path}"


def parse_url(url: str) -> URL:
    """The parsed store URL; UsageError (exit 2) naming it when it is not a database URL at all."""
    try:
        parsed = make_url(_encoded_userinfo(url))
        port = parsed.port  # a port that is not a number fails here, not at the first connection
    except (ArgumentError, ValueError):
        raise UsageError(f"store URL {_masked(url)!r} (--db or CBFSAC_DB) is not a database URL: "
                         f"expected {_URL_FORMS}") from None
    if port is not None and not 0 < port < 65536:
        raise UsageError(f"store URL {_masked(url)!r} (--db or CBFSAC_DB): port {port} is not a TCP port "
                         "(1-65535; PostgreSQL's default is 5432)")
    return parsed


def sqlite_file(url: str) -> Path | None:
    """The database file of a file-backed SQLite URL, else None (in-memory or another backend).

    The path is the one SQLite opens: relative to the working directory, `~` not expanded.
    """
    parsed = parse_url(url)
    if parsed.get_backend_name() != "sqlite" or parsed.database in (None, "", ":memory:"):
        return None
    if parsed.database.startswith("file:"):  # URI filenames: leave them to SQLite
        return None
    return Path(parsed.database)


def check_sqlite_directory(url: str) -> None:
    """UsageError naming the directory when a SQLite store's folder is missing (or the path is a folder): a
    mistyped path must not grow a directory tree (SQLite creates the file only, inside a folder that exists)."""
    path = sqlite_file(url)
    if path is None:
        return
    if path.is_dir():
        raise UsageError(f"store {display_url(url)}: {path} is a directory; name a store file in it, e.g. "
                         f"sqlite:///{path / 'cbfsac.db'}")
    folder = path.parent
    if folder.is_dir():
        return
    what = "is not a directory" if folder.exists() else "does not exist"
    tilde = " (SQLite does not expand ~: write the full path)" if str(path).startswith("~") else ""
    raise UsageError(f"store {display_url(url)}: directory {folder} {what}{tilde}; create it first or fix the path")


def make_engine(url: str, **kwargs: Any) -> Engine:
    """An Engine for any SQLAlchemy URL; SQLite files get WAL, NORMAL sync, busy timeout, foreign keys.

    Lazy: nothing is opened. Raises UsageError for a malformed URL, an unknown backend or a SQLite file in a
    missing directory (never created), StoreError when the backend's driver is not installed.
    Extra keyword arguments go to `sqlalchemy.create_engine`.
    """
    parsed = parse_url(url)
    check_sqlite_directory(url)
    if parsed.get_backend_name() == "postgresql":
        connect_args = {"connect_timeout": PG_CONNECT_TIMEOUT_S, **kwargs.pop("connect_args", {})}
        kwargs.setdefault("pool_pre_ping", True)  # a connection the server dropped is replaced, not lent
        engine = _create(url, parsed, connect_args=connect_args, **kwargs)
        event.listen(engine, "begin", _postgres_on_begin)
        return engine
    if parsed.get_backend_name() != "sqlite":
        return _create(url, parsed, **kwargs)
    connect_args = {"timeout": BUSY_TIMEOUT_S, **kwargs.pop("connect_args", {})}
    engine = _create(url, parsed, connect_args=connect_args, **kwargs)
    event.listen(engine, "connect", _sqlite_on_connect)
    event.listen(engine, "begin", _sqlite_on_begin)
    return engine


def _create(url: str, parsed: URL, **kwargs: Any) -> Engine:
    """create_engine, with an unknown backend or a missing driver (imported here) said in one line."""
    try:
        return create_engine(parsed, **kwargs)  # the parsed URL: a bare "@" of a password already encoded
    except ArgumentError as exc:  # e.g. sqlite://x.db: two slashes, a host where SQLite has none
        slashes = " (SQLite URLs take three slashes before a relative path, four before an absolute one)"
        hint = slashes if parsed.get_backend_name() == "sqlite" else ""
        raise UsageError(f"store URL {display_url(url)} is not valid: {str(exc).splitlines()[0]}{hint}; "
                         f"{_URL_FORMS}") from None
    except NoSuchModuleError:
        hint = "; did you mean postgresql://?" if parsed.get_backend_name() == "postgres" else ""
        raise UsageError(f"store URL {display_url(url)}: unknown database kind {parsed.drivername!r}{hint} "
                         f"({_URL_FORMS})") from None
    except ModuleNotFoundError as exc:
        raise StoreError(_missing_driver(url, parsed, exc.name or "?")) from None


def _missing_driver(url: str, parsed: URL, module: str) -> str:
    """What to install for a backend whose driver module is missing."""
    where = f"store {display_url(url)} needs the Python module {module!r}, which is not installed"
    if parsed.get_backend_name() != "postgresql":
        return f"{where}: install it (pip install {module})"
    if module == "psycopg":
        return f"{where}: {POSTGRES_EXTRA}"
    # Another PostgreSQL driver named in the URL (or SQLAlchemy's default before 2.1, psycopg2).
    return f"{where}: pip install {module}, or {POSTGRES_EXTRA} and write the URL as postgresql+psycopg://..."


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


def _postgres_on_begin(conn: Connection) -> None:
    """Write scopes take the store's advisory write lock (released at commit or rollback); readers do not."""
    if conn.get_execution_options().get(_WRITE_OPTION, False):
        conn.exec_driver_sql(f"SELECT pg_advisory_xact_lock({PG_WRITE_LOCK})")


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
    """The URL with any password masked, for messages (also for a string that is not a URL)."""
    if isinstance(engine_or_url, Engine):
        return engine_or_url.url.render_as_string(hide_password=True)
    try:
        return make_url(_encoded_userinfo(engine_or_url)).render_as_string(hide_password=True)
    except (ArgumentError, ValueError):
        return _masked(engine_or_url)


def _masked(text: str) -> str:
    return _PASSWORD.sub(r"\1***@", text)


#: A URL inside a line of text (a stored command line): a scheme, "://", then up to the next blank.
_URL_IN_TEXT = re.compile(r"[A-Za-z][\w+.-]*://\S+")


def masked_passwords(text: str) -> str:
    """`text` (a command line, a message) with the password of every URL in it masked (display_url): what a run
    stores as its command and what listings print of it, so `--db postgresql://user:secret@...` keeps no secret."""
    return _URL_IN_TEXT.sub(lambda m: display_url(m.group(0)), text)


def store_error(exc: BaseException, url: str) -> CbfsacError | None:
    """The one-line error for a database failure the user's setup causes (server unreachable, database
    missing, a file that is no database, a damaged file); None for anything else (a bug: keep its traceback)."""
    if not isinstance(exc, OperationalError) and type(exc) is not DatabaseError:
        return None
    assert isinstance(exc, DBAPIError)
    reason = _first_line(exc.orig, url)
    where = display_url(url)
    if reason == "file is not a database":
        return StoreError(f"store {where}: {sqlite_file(url) or 'the file'} is not a SQLite database; point --db "
                          "at a cbfsac store or at a file that does not exist yet (it is created)")
    if isinstance(exc, OperationalError):
        backend = parse_url(url).get_backend_name()
        fix = _server_fix(reason, url) if backend == "postgresql" else _file_fix(reason, url)
        return StoreError(f"cannot use store {where}: {reason}" + (f"; {fix}" if fix else ""))
    return StoreError(f"store {where} is damaged: {reason}")


def _file_fix(reason: str, url: str) -> str | None:
    """What to do about a SQLite file the process cannot open or write, by SQLite's message."""
    path = sqlite_file(url)
    folder = path.parent if path is not None else None
    if "unable to open database file" in reason and folder is not None:
        return (f"this user must be able to write the folder {folder or '.'} (SQLite creates the file, and its -wal "
                "and -shm files beside it): check its permissions, or point --db at a folder you own")
    if "readonly database" in reason:
        return ("this user may only read the store: db stats, policy list, runs and report still work; commands "
                "that write need write access to the file and its folder")
    return None


#: What to do about a PostgreSQL server that refused the connection, by a phrase of libpq's message.
_SERVER_FIXES: tuple[tuple[str, str], ...] = (
    ("password authentication failed", "check the user and password in the URL (a password with @ : / or % "
                                       "must be percent-encoded)"),
    ("no password supplied", "the server wants a password: write it in the URL, postgresql://USER:PASSWORD@..."),
    ("does not exist", "create it on the server (createdb -h {host} -p {port} -U {user} {database}) or fix the "
                       "name in the URL"),
    ("no pg_hba.conf entry", "the server does not accept this host or user: allow it in the server's "
                             "pg_hba.conf (host all USER CLIENT_ADDRESS/32 scram-sha-256) and reload it"),
    ("connection refused", "is the server running and listening on {host}:{port}? (listen_addresses in "
                           "postgresql.conf, the port, a firewall) start it or fix the host and port in the URL"),
    ("timeout expired", "no answer from {host}:{port} within {timeout} s: check the host, the port and the "
                        "network between the machines"),
    ("failed to resolve host", "check the host name in the URL"),
    ("too many clients", "the server's max_connections is reached: raise it or run fewer processes"),
)


def _server_fix(reason: str, url: str) -> str | None:
    """The way on for a PostgreSQL connection failure, None when the message is none of the known ones."""
    parsed = parse_url(url)
    lowered = reason.lower()
    for phrase, fix in _SERVER_FIXES:
        if phrase in lowered:
            return fix.format(host=parsed.host or "localhost", port=parsed.port or 5432,
                              user=parsed.username or "USER", database=parsed.database or "DBNAME",
                              timeout=PG_CONNECT_TIMEOUT_S)
    return None


def _first_line(error: BaseException | None, url: str) -> str:
    """The driver's message, first line only, with the URL's password (should a driver echo it) masked as a
    whole word (a one-letter password must not mask every 'p' of the message)."""
    lines = str(error or "").strip().splitlines()
    line = lines[0].strip() if lines else type(error).__name__
    password = make_url(_encoded_userinfo(url)).password
    if not password:
        return line
    return re.sub(rf"(?<![\w]){re.escape(str(password))}(?![\w])", "***", line)


@contextmanager
def user_errors(url: str) -> Iterator[None]:
    """Raise `store_error`'s one-line StoreError in place of the database failures it recognises."""
    try:
        yield
    except DBAPIError as exc:
        error = store_error(exc, url)
        if error is None:
            raise
        raise error from None
