"""The replay buffer D: writing transition tuples, and reading the newest N_d of them for the learner.

Capacity N_d is enforced by what is read, not by deleting: `load_recent(..., newest=N_d)` reads the newest N_d
tuples (of one controller's episodes) in one indexed query, and the learner draws its mini-batches uniformly from
that window in memory (runtime.learning.learner.train_round). `evict_older_than_newest` deletes the tuples whose ids lie
below the newest N_d ids, to bound disk use. Ids come from an autoincrement key (AUTOINCREMENT never reuses an
id on SQLite, nor a sequence on PostgreSQL), so id order is insertion order.
"""

from __future__ import annotations

from functools import lru_cache
from itertools import chain
from typing import Any, NamedTuple

import numpy as np
from sqlalchemy import Connection, Engine, delete, func, select, update

from cbfsac_cli.errors import UsageError
from cbfsac_cli.store.engine import retrying, write_scope
from cbfsac_cli.store.models import NEXT_STATE_FIELDS, STATE_FIELDS, Episode, Transition

_T = Transition.__table__
_E = Episode.__table__
N_STATE = len(STATE_FIELDS)
#: Column order of one inserted transition row.
_INSERT_COLUMNS: tuple[str, ...] = (
    "episode_id",
    "step",
    *STATE_FIELDS,
    "alpha_dot",
    "reward",
    *NEXT_STATE_FIELDS,
    "done",
    "truncated",
    "action",
)
#: Rows per INSERT statement on SQLite: 38 x 25 = 950 parameters, under SQLite's historical 999 limit.
_CHUNK_ROWS = 38
#: Columns of a window row after its id (load_recent): s, a, r, s_next, done.
_WINDOW_COLUMNS = [*[_T.c[n] for n in STATE_FIELDS], _T.c.alpha_dot, _T.c.reward]
_WINDOW_COLUMNS += [*[_T.c[n] for n in NEXT_STATE_FIELDS], _T.c.done]


class EpisodeTransitions(NamedTuple):
    """All stored tuples of one episode in step order, with the truncation flag and step index."""

    step: np.ndarray
    s: np.ndarray
    a: np.ndarray
    r: np.ndarray
    s_next: np.ndarray
    done: np.ndarray
    truncated: np.ndarray


def transition_rows(
    s: np.ndarray,
    a: np.ndarray,
    r: np.ndarray,
    s_next: np.ndarray,
    done: np.ndarray,
    truncated: np.ndarray,
    action: np.ndarray | None = None,
) -> list[tuple[Any, ...]]:
    """Validated rows (s, a, r, s_next, done, truncated, action) as tuples; raises ValueError on bad
    shapes/values. action: the actor's unit actions (T,), or None (stored NULL: the learner unscales a).

    Non-finite values are refused: SQLite stores NaN as NULL, which the NOT NULL columns reject anyway.
    """
    s, s_next = np.asarray(s, dtype=np.float64), np.asarray(s_next, dtype=np.float64)
    n = s.shape[0] if s.ndim == 2 else -1
    if s.shape != (n, N_STATE) or s_next.shape != (n, N_STATE):
        raise ValueError(f"s and s_next must be (T, {N_STATE}), got {s.shape} and {s_next.shape}")
    vectors = [np.asarray(x).reshape(-1) for x in (a, r, done, truncated)]
    if any(v.shape != (n,) for v in vectors):
        raise ValueError(f"a, r, done, truncated must be ({n},), got {[v.shape for v in vectors]}")
    reals = np.column_stack([s, vectors[0].astype(np.float64), vectors[1].astype(np.float64), s_next])
    if not np.isfinite(reals).all():
        raise ValueError("transitions hold NaN or inf values")
    units: list[float | None] = [None] * n
    if action is not None:
        unit = np.asarray(action, dtype=np.float64).reshape(-1)
        if unit.shape != (n,) or not np.isfinite(unit).all():
            raise ValueError(f"action must be ({n},) finite values, got {unit.shape}")
        units = unit.tolist()
    flags = zip(vectors[2].astype(bool).tolist(), vectors[3].astype(bool).tolist(), units, strict=True)
    return [(*row, d, tr, u) for row, (d, tr, u) in zip(reals.tolist(), flags, strict=True)]


@lru_cache(maxsize=8)
def _values_sql(rows: int) -> str:
    """A qmark-style INSERT of `rows` transitions in one statement (multi-row VALUES)."""
    group = "(" + ", ".join("?" * len(_INSERT_COLUMNS)) + ")"
    return f"INSERT INTO transitions ({', '.join(_INSERT_COLUMNS)}) VALUES {', '.join([group] * rows)}"


def insert_rows(conn: Connection, episode_id: int, first_step: int, rows: list[tuple[Any, ...]]) -> None:
    """Insert `transition_rows` output as steps first_step.. of an episode, in the caller's transaction.

    SQLite: multi-row VALUES statements of `_CHUNK_ROWS` rows through one DBAPI executemany. SQLAlchemy's
    per-row parameter processing cost ~3x SQLite's own work (measured ~20 k rows/s), one row per statement
    ~110 k rows/s and 40 rows per statement ~175 k rows/s of CPU. PostgreSQL through psycopg 3: one COPY
    FROM STDIN in the same transaction (SQLAlchemy's batched executemany measured ~13 k rows/s there; see
    bench/store.py for COPY's figure). Other drivers get a Core executemany, which SQLAlchemy batches for them.
    """
    params = [(episode_id, first_step + i, *row) for i, row in enumerate(rows)]
    if not params:
        return
    if conn.dialect.name == "postgresql" and conn.dialect.driver == "psycopg":
        _copy_rows(conn, params)
        return
    if conn.dialect.paramstyle != "qmark":
        conn.execute(_T.insert(), [dict(zip(_INSERT_COLUMNS, row, strict=True)) for row in params])
        return
    whole = len(params) - len(params) % _CHUNK_ROWS
    chunks = [tuple(chain.from_iterable(params[k : k + _CHUNK_ROWS])) for k in range(0, whole, _CHUNK_ROWS)]
    if chunks:
        conn.exec_driver_sql(_values_sql(_CHUNK_ROWS), chunks)
    if whole < len(params):
        conn.exec_driver_sql(_values_sql(len(params) - whole), tuple(chain.from_iterable(params[whole:])))


def _copy_sql(columns: tuple[str, ...]) -> str:
    return f"COPY transitions ({', '.join(columns)}) FROM STDIN (FORMAT BINARY)"


#: PostgreSQL's binary COPY: signature, flags, header extension length; a field count of -1 ends the data.
_COPY_HEADER = b"PGCOPY\n\xff\r\n\x00" + bytes(8)
_COPY_TRAILER = b"\xff\xff"
#: One COPY row: a field count, then each column's length and big-endian value (int4 ids, float8, bool, float8
#: action). A NULL has length -1 and no value, which a fixed-width row cannot hold: rows without actions (all of
#: an episode's, or none) go without the action column, which then defaults to NULL.
_COPY_WIRE = [(">i4", 4), (">i4", 4), *[(">f8", 8)] * (2 * N_STATE + 2), ("u1", 1), ("u1", 1), (">f8", 8)]


def _copy_row(wire: list[tuple[str, int]]) -> np.dtype:
    return np.dtype([("fields", ">i2"), *[item for i, (kind, _) in enumerate(wire)
                                          for item in ((f"len{i}", ">i4"), (f"val{i}", kind))]])


_COPY_ROWS = {True: _copy_row(_COPY_WIRE), False: _copy_row(_COPY_WIRE[:-1])}


def _copy_rows(conn: Connection, params: list[tuple[Any, ...]]) -> None:
    """The rows as one binary COPY FROM STDIN, built by numpy, on the connection's own DBAPI cursor (so inside
    its transaction). psycopg's row-by-row write_row cost ~30 us per 24-column row, as slow as executemany."""
    with_action = all(row[-1] is not None for row in params)
    if not with_action:
        if any(row[-1] is not None for row in params):
            raise ValueError("an episode's transitions carry an action each, or none")
        params = [row[:-1] for row in params]
    wire = _COPY_WIRE if with_action else _COPY_WIRE[:-1]
    values = np.asarray(params, dtype=np.float64)
    block = np.empty(len(params), dtype=_COPY_ROWS[with_action])
    block["fields"] = len(wire)
    for i, (_, size) in enumerate(wire):
        block[f"len{i}"] = size
        block[f"val{i}"] = values[:, i]
    cursor = conn.connection.dbapi_connection.cursor()  # type: ignore[union-attr]
    columns = _INSERT_COLUMNS if with_action else _INSERT_COLUMNS[:-1]
    try:
        with cursor.copy(_copy_sql(columns)) as copy:
            copy.write(_COPY_HEADER + block.tobytes() + _COPY_TRAILER)
    finally:
        cursor.close()


def insert_episode_transitions(
    engine: Engine,
    episode_id: int,
    s: np.ndarray,
    a: np.ndarray,
    r: np.ndarray,
    s_next: np.ndarray,
    done: np.ndarray,
    truncated: np.ndarray,
    action: np.ndarray | None = None,
) -> int:
    """Append T tuples to an existing episode in ONE transaction; returns T.

    Steps are numbered from the episode's current `n_transitions`, which grows by T in the same transaction.
    Prefer `record_episode`, which writes the episode row, its tuples and its trace together.
    """
    rows = transition_rows(s, a, r, s_next, done, truncated, action)
    with write_scope(engine) as conn:
        offset = conn.execute(select(_E.c.n_transitions).where(_E.c.id == episode_id)).scalar_one_or_none()
        if offset is None:
            raise UsageError(f"episode {episode_id} does not exist")
        insert_rows(conn, episode_id, offset, rows)
        conn.execute(update(_E).where(_E.c.id == episode_id).values(n_transitions=offset + len(rows)))
    return len(rows)


@retrying
def count_transitions(engine: Engine, controller: str | None = None) -> int:
    """Number of stored tuples (of episodes run with `controller` when given: what its learner draws from)."""
    query = select(func.count()).select_from(_T)
    if controller is not None:
        query = query.join(_E, _E.c.id == _T.c.episode_id).where(_E.c.controller == controller)
    with engine.connect() as conn:
        return int(conn.execute(query).scalar_one())


@retrying
def max_transition_id(engine: Engine) -> int:
    """The newest tuple's id, 0 for an empty buffer; the asynchronous trainer's bookmark."""
    with engine.connect() as conn:
        return int(conn.execute(select(func.max(_T.c.id))).scalar_one() or 0)


@retrying
def transitions_since(engine: Engine, after_id: int) -> int:
    """How many tuples have an id above `after_id` (new since the bookmark); compare it with N_r."""
    with engine.connect() as conn:
        query = select(func.count()).select_from(_T).where(_T.c.id > after_id)
        return int(conn.execute(query).scalar_one())


def evict_older_than_newest(engine: Engine, keep: int) -> int:
    """Delete the tuples with ids up to max_id - `keep` (below the newest-`keep` id window); returns rows deleted.

    Episode rows keep their `n_transitions` (what was recorded); only the buffer is trimmed.
    """
    if keep < 0:
        raise ValueError("keep must be >= 0")
    with write_scope(engine) as conn:
        last = conn.execute(select(func.max(_T.c.id))).scalar_one()
        if last is None:
            return 0
        return int(conn.execute(delete(_T).where(_T.c.id <= int(last) - keep)).rowcount)


def episode_transitions(engine: Engine, episode_id: int) -> EpisodeTransitions:
    """Every stored tuple of one episode, in step order (empty arrays when it has none)."""
    columns = [_T.c.step, *[_T.c[n] for n in STATE_FIELDS], _T.c.alpha_dot, _T.c.reward]
    columns += [*[_T.c[n] for n in NEXT_STATE_FIELDS], _T.c.done, _T.c.truncated]
    query = select(*columns).where(_T.c.episode_id == episode_id).order_by(_T.c.step)
    with engine.connect() as conn:
        rows = [tuple(row) for row in conn.execute(query)]
    data = np.asarray(rows, dtype=np.float64).reshape(-1, len(columns))
    k = 1 + N_STATE
    return EpisodeTransitions(
        step=data[:, 0].astype(np.int64),
        s=data[:, 1:k],
        a=data[:, k],
        r=data[:, k + 1],
        s_next=data[:, k + 2 : k + 2 + N_STATE],
        done=data[:, -2].astype(bool),
        truncated=data[:, -1].astype(bool),
    )


class RecentWindow(NamedTuple):
    """The newest tuples of one controller's episodes, oldest first: ids (n,); s, s_next (n, 9) in STATE_FIELDS
    order; a (n,) alpha_dot [1/s^2]; r (n,); done (n,) bool, d_t; then the episode each tuple belongs to (n,)
    (what it was collected with: episodes.policy_version, run_id)."""

    ids: np.ndarray
    s: np.ndarray
    a: np.ndarray
    r: np.ndarray
    s_next: np.ndarray
    done: np.ndarray
    episode_id: np.ndarray = np.zeros(0, np.int64)
    action: np.ndarray = np.zeros(0)  # the actor's unit action, NaN where none was stored (before revision 0003)


def _placeholder(paramstyle: str, k: int) -> str:
    """The DBAPI driver's marker for the k-th (0-based) bound parameter."""
    if paramstyle == "qmark":
        return "?"
    if paramstyle in ("format", "pyformat"):
        return "%s"
    if paramstyle == "numeric":
        return f":{k + 1}"
    raise UsageError(f"unsupported DBAPI paramstyle {paramstyle!r}")


def _recent_sql(paramstyle: str, newest: int, controller: str | None, robot: str | None) -> tuple[str, list[str]]:
    """The window query and its bound parameters: the newest `newest` ids (of the matching episodes), newest first.

    The strings are bound, never inlined; the only literal is the integer limit."""
    names = ", ".join(f"t.{column.name}" for column in (_T.c.id, *_WINDOW_COLUMNS, _T.c.episode_id))
    names += ", CASE WHEN t.action IS NULL THEN 1 ELSE 0 END, COALESCE(t.action, 0.0)"  # no NaN in SQLite
    sql = f"SELECT {names} FROM transitions AS t"
    filters, values = [], []
    for column, value in (("controller", controller), ("robot", robot)):
        if value is not None:
            filters.append(f"e.{column} = {_placeholder(paramstyle, len(values))}")
            values.append(value)
    if filters:
        sql += " JOIN episodes AS e ON e.id = t.episode_id WHERE " + " AND ".join(filters)
    return sql + f" ORDER BY t.id DESC LIMIT {int(newest)}", values


@retrying
def load_recent(engine: Engine, newest: int, controller: str | None = None, robot: str | None = None) -> RecentWindow:
    """The newest `newest` (N_d) tuples, optionally only those of episodes run with `controller` / `robot`, with
    each one's episode id.

    One indexed query per training round; the trainer then draws its mini-batches uniformly from this window in
    memory, so the tuples it sees are exactly the newest N_d of that controller. It reads the DBAPI cursor's
    plain tuples straight into one float64 array: going through SQLAlchemy's Row objects cost about as much
    again as the query (np.asarray over Rows probes each for the array protocol; bench/store.py times both).
    """
    width = 4 + len(_WINDOW_COLUMNS)
    with engine.connect() as conn:
        sql, values = _recent_sql(conn.dialect.paramstyle, newest, controller, robot)
        cursor = conn.connection.cursor()
        try:
            cursor.execute(sql, tuple(values))
            rows = cursor.fetchall()
        finally:
            cursor.close()
    if not rows:
        return RecentWindow(np.zeros(0, np.int64), np.zeros((0, N_STATE)), np.zeros(0), np.zeros(0),
                            np.zeros((0, N_STATE)), np.zeros(0, bool))
    data = np.fromiter(chain.from_iterable(reversed(rows)), dtype=np.float64, count=len(rows) * width)
    data = data.reshape(len(rows), width)
    ids = data[:, 0].astype(np.int64)
    body = data[:, 1:]
    return RecentWindow(ids=ids, s=body[:, :N_STATE], a=body[:, N_STATE], r=body[:, N_STATE + 1],
                        s_next=body[:, N_STATE + 2: 2 * N_STATE + 2], done=body[:, 2 * N_STATE + 2] > 0.5,
                        episode_id=body[:, 2 * N_STATE + 3].astype(np.int64),
                        action=np.where(body[:, 2 * N_STATE + 4] > 0.5, np.nan, body[:, 2 * N_STATE + 5]))
