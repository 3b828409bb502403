"""Runs: one row per command that writes to the store: what ran, with which config, how it ended."""

from __future__ import annotations

import json
import os
import socket
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

from sqlalchemy import Engine, Row, func, select, update
from sqlalchemy.exc import DBAPIError

from cbfsac_cli.errors import UsageError
from cbfsac_cli.store._json import jsonable
from cbfsac_cli.store.engine import read_scope, retrying, write_scope
from cbfsac_cli.store.models import Episode, Policy, Run

_R = Run.__table__
#: Values of `runs.status`.
RUN_STATUSES: tuple[str, ...] = ("running", "done", "failed", "interrupted", "crashed")


@dataclass(frozen=True)
class RunInfo:
    """A run as plain data; times are timezone-aware UTC (ended_at None while running)."""

    id: int
    kind: str
    command: str
    config: dict[str, Any]
    version: str
    started_at: datetime
    ended_at: datetime | None
    status: str
    notes: str | None
    owner_host: str | None = None
    owner_pid: int | None = None
    alpha: str | None = None  # an eval run's alpha (the constant, or "none", "schedule", "sac vN"): models.Run.alpha


def _utc(moment: datetime | None) -> datetime | None:
    """SQLite hands back naive datetimes; everything stored is UTC, so say so."""
    if moment is None or moment.tzinfo is not None:
        return moment
    return moment.replace(tzinfo=UTC)


def _info(row: Row[Any]) -> RunInfo:
    """A runs row as RunInfo."""
    fields = dict(row._mapping)
    fields["started_at"], fields["ended_at"] = _utc(fields["started_at"]), _utc(fields["ended_at"])
    return RunInfo(**fields)


@retrying
def start_run(
    engine: Engine,
    kind: str,
    command: str,
    config: Mapping[str, Any] | str,
    version: str,
    notes: str | None = None,
    alpha: str | None = None,
) -> int:
    """Record the start of a run (status "running"); `config` is the resolved config (dict or JSON text); alpha:
    an eval run's alpha label (RunInfo.alpha)."""
    if not kind or len(kind) > 32:
        raise ValueError("run kind must be 1 to 32 characters")
    with write_scope(engine) as conn:
        return _insert_run(conn, kind, command, config, version, notes, alpha)


def _insert_run(conn, kind: str, command: str, config: Mapping[str, Any] | str, version: str,  # noqa: ANN001
                notes: str | None, alpha: str | None = None) -> int:
    """Insert a running run owned by this process on `conn`; its id."""
    resolved = json.loads(config) if isinstance(config, str) else jsonable(config)
    values = {"kind": kind, "command": command, "config": resolved, "version": version,
              "started_at": datetime.now(UTC), "status": "running", "notes": notes, "alpha": alpha, **_me()}
    return int(conn.execute(_R.insert().values(**values)).inserted_primary_key[0])


def _me() -> dict[str, Any]:
    """This process as a run's owner."""
    return {"owner_host": socket.gethostname(), "owner_pid": os.getpid()}


def _owner_alive(host: str | None, pid: int | None) -> bool:
    """Whether a run's owner may still be running: on this host, whether its process exists; on another host it
    is assumed to (only its own host can tell). A run without an owner predates migration 0002 (every process
    of that code is gone once the store is migrated): not alive."""
    if host is None or pid is None:
        return False
    if host != socket.gethostname():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


@retrying
def reap_crashed(engine: Engine) -> list[int]:
    """Mark `crashed` every running run whose owner process on this host is gone (kill -9, a power cut, an
    out-of-memory kill: nothing ran to end it), with ended_at now; returns their ids. Runs owned on other hosts
    are left to those hosts (`cbfsac runs end`). On a store this user cannot write (a read-only file or role)
    nothing is marked and [] comes back: readers show such a run as probably crashed (`shown_status`)."""
    with read_scope(engine) as conn:
        rows = conn.execute(select(_R.c.id, _R.c.owner_host, _R.c.owner_pid).where(_R.c.status == "running")).all()
    dead = [int(i) for i, host, pid in rows if not _owner_alive(host, pid)]
    if dead:
        try:
            with write_scope(engine) as conn:
                conn.execute(update(_R).where(_R.c.id.in_(dead), _R.c.status == "running")
                             .values(status="crashed", ended_at=datetime.now(UTC)))
        except DBAPIError as exc:
            if not refuses_writes(exc):
                raise
            return []
    return dead


#: SQLSTATEs of a PostgreSQL server refusing a write: no privilege, a read-only transaction (a hot standby, or
#: default_transaction_read_only).
_READ_ONLY_STATES = frozenset({"42501", "25006"})


def refuses_writes(exc: DBAPIError) -> bool:
    """Whether the store refused a write because this user may only read it (not any other failure)."""
    orig = getattr(exc, "orig", None)
    if getattr(orig, "sqlstate", None) in _READ_ONLY_STATES:
        return True
    text = str(orig).lower()
    return "readonly database" in text or ("read-only" in text and "transaction" in text)


def _shown(status: str, host: str | None, pid: int | None) -> str:
    """The stored status, or "probably crashed" for a run still marked running whose owner process on this host
    is gone: crashed, though the store was not written to say so (read-only). Another host's run cannot be
    judged from here."""
    return "probably crashed" if status == "running" and not _owner_alive(host, pid) else status


def shown_status(run: RunInfo) -> str:
    """The status a listing shows for `run` (_shown)."""
    return _shown(run.status, run.owner_host, run.owner_pid)


@retrying
def status_counts(engine: Engine) -> dict[str, int]:
    """Runs per shown status, from the three columns it needs (not every run's config)."""
    with read_scope(engine) as conn:
        rows = conn.execute(select(_R.c.status, _R.c.owner_host, _R.c.owner_pid)).all()
    return dict(sorted(Counter(_shown(status, host, pid) for status, host, pid in rows).items()))


@retrying
def end_crashed(engine: Engine, run_id: int, reason: str, force: bool = False) -> RunInfo:
    """Mark the running run `run_id` crashed now, with `reason` in its notes (`cbfsac runs end`): for a run whose
    machine died, which no process will end. Refused (UsageError) for a run that is not running or whose owner is
    alive on this host, and without `force` for one owned by another host (only that host can tell whether it
    still runs). Returns the run as it is now."""
    run = find_run(engine, run_id)
    if run is None:
        raise UsageError(f"run {run_id} does not exist")
    if run.status != "running":
        raise UsageError(f"run {run_id} is not running (it is {run.status}): nothing to end")
    here = run.owner_host == socket.gethostname()
    if here and _owner_alive(run.owner_host, run.owner_pid):
        raise UsageError(f"run {run_id} is alive here (pid {run.owner_pid}): stop it with Ctrl-C or SIGTERM, which "
                         "keeps its finished work")
    if not here and run.owner_host is not None and not force:
        raise UsageError(f"run {run_id} belongs to pid {run.owner_pid} on {run.owner_host}: this host cannot tell "
                         f"whether it still runs; if that machine is gone, add --force")
    with write_scope(engine) as conn:
        conn.execute(update(_R).where(_R.c.id == run_id, _R.c.status == "running")
                     .values(status="crashed", ended_at=datetime.now(UTC),
                             notes=_with_error(run.notes, f"ended by `cbfsac runs end`: {reason}")))
    ended = find_run(engine, run_id)
    assert ended is not None
    return ended


@retrying
def run_counts(engine: Engine) -> tuple[dict[int, int], dict[int, int]]:
    """({run id: episodes it recorded}, {run id: policy versions it published}); runs with none are absent."""
    with read_scope(engine) as conn:
        episodes = conn.execute(select(Episode.run_id, func.count()).group_by(Episode.run_id)).all()
        versions = conn.execute(select(Policy.run_id, func.count()).where(Policy.run_id.is_not(None))
                                .group_by(Policy.run_id)).all()
    return {int(r): int(n) for r, n in episodes}, {int(r): int(n) for r, n in versions}


@retrying
def start_learner_run(engine: Engine, kind: str, command: str, config: Mapping[str, Any] | str, version: str,
                      controller: str) -> int:
    """start_run for a run that publishes policy versions for `controller` (train, train --watch, a collect that
    trains): refused, naming the other, while a live run already is that controller's learner on this store. One
    learner per controller keeps one lineage (two collectors and a watcher built three interleaved ones, and
    `latest` flipped between them)."""
    reap_crashed(engine)
    mark = json.dumps({"learner": controller})
    with write_scope(engine) as conn:
        rows = conn.execute(select(_R.c.id, _R.c.kind, _R.c.owner_host, _R.c.owner_pid)
                            .where(_R.c.status == "running", _R.c.notes == mark)).all()
        for other, other_kind, host, pid in rows:
            if _owner_alive(host, pid):
                raise UsageError(f"run {other} ({other_kind}, pid {pid} on {host}) is already the {controller} "
                                 f"learner on this store: collect beside it with --updates-per-episode 0 and "
                                 f"--policy latest, or stop it first")
        return _insert_run(conn, kind, command, config, version, mark)


@retrying
def claim_run(engine: Engine, run_id: int) -> None:
    """Take the lease of run `run_id` for this process (a resume): refused with the owner named while another
    live process holds it, so two resumes cannot run the same jobs; afterwards the run is running again, owned
    by this process."""
    with write_scope(engine) as conn:
        row = conn.execute(select(_R.c.status, _R.c.owner_host, _R.c.owner_pid).where(_R.c.id == run_id)
                           .with_for_update()).first()
        if row is None:
            raise UsageError(f"run {run_id} does not exist")
        status, host, pid = row
        if status == "running" and _owner_alive(host, pid) and (host, pid) != (socket.gethostname(), os.getpid()):
            raise UsageError(f"run {run_id} is in progress (pid {pid} on {host}): let it finish or stop it, then "
                             "resume")
        conn.execute(update(_R).where(_R.c.id == run_id).values(status="running", ended_at=None, **_me()))


def failure_reason(exc: BaseException) -> str:
    """The one line a failed run keeps: the exception's type and the first line of its message."""
    message = str(exc).strip().splitlines()
    text = f"{type(exc).__name__}: {message[0]}" if message else type(exc).__name__
    return text if len(text) <= 300 else text[:297] + "..."


@retrying
def end_run(engine: Engine, run_id: int, status: str = "done", notes: str | None = None,
            reason: str | None = None) -> None:
    """Mark a run finished now with `status` (one of RUN_STATUSES); `notes`, when given, replace the old;
    `reason` (why it failed) is added to the notes' JSON object as "error" (a plain-text note is kept beside it)."""
    if status not in RUN_STATUSES:
        raise ValueError(f"run status must be one of {RUN_STATUSES}, got {status!r}")
    values: dict[str, Any] = {"ended_at": datetime.now(UTC), "status": status}
    if notes is not None:
        values["notes"] = notes
    if reason is not None:
        values["notes"] = _with_error(notes if notes is not None else _notes_of(engine, run_id), reason)
    with write_scope(engine) as conn:
        if conn.execute(update(_R).where(_R.c.id == run_id).values(**values)).rowcount == 0:
            raise UsageError(f"run {run_id} does not exist")


def _notes_of(engine: Engine, run_id: int) -> str | None:
    with engine.connect() as conn:
        return conn.execute(select(_R.c.notes).where(_R.c.id == run_id)).scalar_one_or_none()


def _with_error(notes: str | None, reason: str) -> str:
    """notes (a JSON object, plain text or None) with {"error": reason} added."""
    try:
        parsed = json.loads(notes) if notes else {}
    except ValueError:
        parsed = {"note": notes}
    if not isinstance(parsed, dict):
        parsed = {"note": notes}
    return json.dumps({**parsed, "error": reason})


@retrying
def find_run(
    engine: Engine, run_id: int | None = None, *, kind: str | None = None, status: str | None = None
) -> RunInfo | None:
    """The run with `run_id`, else the newest run matching `kind`/`status`; None when there is none."""
    query = select(_R)
    if run_id is not None:
        query = query.where(_R.c.id == run_id)
    if kind is not None:
        query = query.where(_R.c.kind == kind)
    if status is not None:
        query = query.where(_R.c.status == status)
    with engine.connect() as conn:
        row = conn.execute(query.order_by(_R.c.id.desc()).limit(1)).first()
    return None if row is None else _info(row)


@retrying
def list_runs(engine: Engine, kind: str | None = None) -> list[RunInfo]:
    """All runs (of one kind), oldest first."""
    query = select(_R).order_by(_R.c.id)
    if kind is not None:
        query = query.where(_R.c.kind == kind)
    with engine.connect() as conn:
        return [_info(row) for row in conn.execute(query)]
