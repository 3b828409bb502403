"""A summary of a store for `cbfsac db stats`: row counts, world sets, newest policy, schema revision."""

from __future__ import annotations

from dataclasses import dataclass

from sqlalchemy import Engine, func, select

from cbfsac_cli.store.engine import display_url, read_scope
from cbfsac_cli.store.models import Base
from cbfsac_cli.store.policies import PolicyMeta, latest_policy
from cbfsac_cli.store.runs import reap_crashed, status_counts
from cbfsac_cli.store.schema import current_revision, head_revision
from cbfsac_cli.store.worlds import world_sets


@dataclass(frozen=True)
class StoreStats:
    """What a store holds."""

    url: str
    revision: str | None
    head: str
    row_counts: dict[str, int]
    world_sets: list[tuple[str, int]]
    latest_policy: PolicyMeta | None
    run_statuses: dict[str, int]


def row_counts(engine: Engine) -> dict[str, int]:
    """Rows per table of the schema, in one snapshot."""
    with read_scope(engine) as conn:
        return {
            name: int(conn.execute(select(func.count()).select_from(table)).scalar_one())
            for name, table in Base.metadata.tables.items()
        }


def store_stats(engine: Engine) -> StoreStats:
    """Summary of a store at head (call `check_at_head` or `open_store` first)."""
    return StoreStats(
        url=display_url(engine),
        revision=current_revision(engine),
        head=head_revision(),
        row_counts=row_counts(engine),
        world_sets=world_sets(engine),
        latest_policy=latest_policy(engine),
        run_statuses=run_statuses(engine),
    )


def run_statuses(engine: Engine) -> dict[str, int]:
    """Runs per status, after marking crashed the running ones whose process on this host is gone; on a store
    this user cannot write, those count as "probably crashed" instead."""
    reap_crashed(engine)
    return status_counts(engine)
