"""One finished episode into the store: what both executors do with a result (runtime.execution.executor in
this process, runtime.execution.ray_executor in a Ray worker). Its own module so that neither executor imports the
other's."""

from __future__ import annotations

from typing import TYPE_CHECKING

# Light to import, as runtime.execution.executor: the store is imported where used.
if TYPE_CHECKING:
    from sqlalchemy.engine import Engine

    from cbfsac_cli.runtime.episode.loop import EpisodeResult


def record(engine: Engine, run_id: int, result: EpisodeResult) -> int:
    """One finished episode into run `run_id` (episode row, tuples, trace in one transaction); its id."""
    from cbfsac_cli.store import episodes as episode_store

    return episode_store.record_episode(engine, run_id, result.meta, result.transitions, result.trace)
