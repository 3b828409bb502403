"""Bounded growth: drop old policy weights and old transitions (`cbfsac db prune`).

A trained version's full checkpoint is ~3 MB (networks, targets, optimiser state; issue 12 measured 99 % of a store
after 20 episodes); superseded ones keep only their actor (runtime.learning.learner.save_agent), still 0.28 MB each.
Pruning keeps every version's metadata row (lineage, metrics, what an episode acted with) and drops the weights
of all but the newest versions per controller; a pruned version then cannot be loaded, and says so. Old
transitions go by age (the replay window samples the newest anyway).
"""

from __future__ import annotations

from dataclasses import dataclass

from sqlalchemy import Engine, delete, func, select, update

from cbfsac_cli.store.engine import read_scope, sqlite_file, write_scope
from cbfsac_cli.store.models import Policy, Transition

_P, _T = Policy.__table__, Transition.__table__
#: Bytes one transitions row takes on disk, about (27 floats, 2 booleans, ids and the row overhead) [B].
TRANSITION_ROW_BYTES = 260


@dataclass(frozen=True)
class PruneResult:
    """What a prune dropped (or, dry_run, would drop): policy versions whose weights go and their bytes, old
    transitions and their estimated bytes; file_bytes_before/after: the SQLite file's size, or on PostgreSQL the
    on-disk size of the pruned tables with their TOAST and indexes (pg_total_relation_size)."""

    policies: int
    policy_bytes: int
    transitions: int
    transition_bytes: int
    dry_run: bool
    file_bytes_before: int | None = None
    file_bytes_after: int | None = None


def _doomed_versions(conn, keep: int) -> list[int]:  # noqa: ANN001 - a Connection
    """Versions with weights, beyond the newest `keep` of their controller."""
    rows = conn.execute(select(_P.c.version, _P.c.controller).where(func.length(_P.c.weights) > 0)
                        .order_by(_P.c.version.desc())).all()
    seen: dict[str | None, int] = {}
    doomed = []
    for version, controller in rows:
        seen[controller] = seen.get(controller, 0) + 1
        if seen[controller] > keep:
            doomed.append(int(version))
    return doomed


def _transition_cutoff(conn, keep: int) -> int | None:  # noqa: ANN001
    """The id of the oldest transition to keep (None: keep them all)."""
    return conn.execute(select(_T.c.id).order_by(_T.c.id.desc()).offset(keep).limit(1)).scalar_one_or_none()


def _vacuum(engine: Engine) -> None:
    """Give the freed pages back to the file system: VACUUM outside any transaction (the driver connection's
    autocommit mode, see store.engine), then a WAL checkpoint so the main file shrinks now."""
    raw = engine.raw_connection()
    try:
        raw.driver_connection.execute("VACUUM")
        raw.driver_connection.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    finally:
        raw.close()


#: The tables a prune writes (PostgreSQL vacuums these).
_PRUNED = ("policies", "transitions")


def _postgres_bytes(engine: Engine) -> int:
    """The pruned tables' size on disk, TOAST (the weights) and indexes included [B]."""
    with read_scope(engine) as conn:
        return int(sum(conn.execute(select(func.pg_total_relation_size(name))).scalar_one() for name in _PRUNED))


def _postgres_vacuum(engine: Engine, full: bool) -> None:
    """VACUUM the pruned tables (outside a transaction): their dead rows' space is reused by the next writes;
    FULL rewrites them and gives it back to the file system, under an exclusive lock while it runs."""
    with engine.connect().execution_options(isolation_level="AUTOCOMMIT") as conn:
        conn.exec_driver_sql(f"VACUUM {'(FULL, ANALYZE)' if full else '(ANALYZE)'} {', '.join(_PRUNED)}")


def _size(engine: Engine, path: object) -> int | None:
    if path is not None:
        return path.stat().st_size if path.exists() else None  # type: ignore[attr-defined]
    return _postgres_bytes(engine) if engine.dialect.name == "postgresql" else None


def prune(engine: Engine, keep_policies: int | None = None, keep_transitions: int | None = None,
          dry_run: bool = False, full: bool = False) -> PruneResult:
    """Keep the newest `keep_policies` weights per controller and the newest `keep_transitions` transitions
    (None: leave that table alone); with dry_run only count. SQLite files are vacuumed so the bytes are freed;
    on PostgreSQL the pruned tables are vacuumed (full: VACUUM FULL, which returns the bytes to the file system
    but locks the tables while it rewrites them)."""
    if keep_policies is not None and keep_policies < 1:
        raise ValueError(f"keep_policies must be >= 1, got {keep_policies}")
    if keep_transitions is not None and keep_transitions < 0:
        raise ValueError(f"keep_transitions must be >= 0, got {keep_transitions}")
    with read_scope(engine) as conn:
        doomed = _doomed_versions(conn, keep_policies) if keep_policies is not None else []
        policy_bytes = int(conn.execute(select(func.coalesce(func.sum(func.length(_P.c.weights)), 0))
                                        .where(_P.c.version.in_(doomed))).scalar_one()) if doomed else 0
        cutoff = _transition_cutoff(conn, keep_transitions) if keep_transitions is not None else None
        old = int(conn.execute(select(func.count()).select_from(_T).where(_T.c.id <= cutoff)).scalar_one()) \
            if cutoff is not None else 0
    path = sqlite_file(str(engine.url))
    before = _size(engine, path)
    if dry_run or (not doomed and not old):
        return PruneResult(len(doomed), policy_bytes, old, old * TRANSITION_ROW_BYTES, dry_run, before, before)
    with write_scope(engine) as conn:
        if doomed:
            conn.execute(update(_P).where(_P.c.version.in_(doomed)).values(weights=b""))
        if old:
            conn.execute(delete(_T).where(_T.c.id <= cutoff))
    if path is not None:
        _vacuum(engine)
    elif engine.dialect.name == "postgresql":
        _postgres_vacuum(engine, full)
    after = _size(engine, path)
    return PruneResult(len(doomed), policy_bytes, old, old * TRANSITION_ROW_BYTES, False, before, after)
