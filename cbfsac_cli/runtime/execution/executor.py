"""Where a command's episodes run, behind one small interface: local worker processes (the default) or a Ray
cluster (`--executor ray`, runtime.execution.ray_executor, imported only then: `cbfsac --help` never loads Ray).

An executor runs Jobs and streams (job, result) back as they finish (or in job order), and with `record_into`
(a run id) it also records each episode in the store, in one transaction, as it finishes: the local executor in
this process (its workers never touch the store), Ray in the worker that ran it, on a store engine that
worker opens itself from the URL, when the store is a server every node reaches (PostgreSQL); an ordered
stream, and a SQLite file (on this machine only), are recorded here. Either way an interruption keeps every
finished episode, and `--resume` skips it.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

from cbfsac_cli.runtime.execution.recording import record

# Light to import (the CLI builds an ExecutorSpec before the workers' fork server starts): the episode machinery
# and the store are imported where used.
if TYPE_CHECKING:
    from sqlalchemy.engine import Engine

    from cbfsac_cli.runtime.episode.loop import EpisodeResult
    from cbfsac_cli.runtime.execution.pool import Job, WorkerSetup

#: The values of --executor.
EXECUTORS: tuple[str, ...] = ("local", "ray")


@dataclass(frozen=True)
class ExecutorSpec:
    """What the command line asked for. workers: local processes (None: 1) or Ray episodes in flight (None:
    the cluster's CPUs); ray_address: --ray-address, else RAY_ADDRESS, else None (a private Ray instance on
    this machine for the command)."""

    kind: str = "local"
    workers: int | None = None
    ray_address: str | None = None


class EpisodeExecutor(Protocol):
    """Runs episodes somewhere; a context manager, `run` may be called many times."""

    workers: int

    def run(self, jobs: Iterable[Job], ordered: bool = False, record_into: int | None = None,
            ready: Callable[[], bool] | None = None) -> Iterator[tuple[Job, EpisodeResult]]:
        """(job, result) as episodes finish (in job order when `ordered`), each recorded into run
        `record_into` first when given. Jobs are read lazily, one as a worker frees up (with `ready`: only while
        it holds and once the results finished so far are recorded and handed on: streaming.stream_results); closing
        the iterator (or Ctrl-C) cancels the episodes not yet finished."""
        ...

    def close(self) -> None: ...

    def __enter__(self) -> EpisodeExecutor: ...

    def __exit__(self, *exc: object) -> None: ...


class LocalExecutor:
    """Worker processes of this machine (runtime.execution.pool): the store is written here, by this process."""

    def __init__(self, setup: WorkerSetup, workers: int | None, engine: Engine) -> None:
        from cbfsac_cli.runtime.execution.pool import WorkerPool

        self._pool = WorkerPool(setup, workers or 1)
        self.workers = self._pool.workers
        self._engine = engine

    def __enter__(self) -> LocalExecutor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._pool.close()

    def run(self, jobs: Iterable[Job], ordered: bool = False, record_into: int | None = None,
            ready: Callable[[], bool] | None = None) -> Iterator[tuple[Job, EpisodeResult]]:
        for job, result in self._pool.run(jobs, ordered, ready):
            if record_into is not None:
                record(self._engine, record_into, result)
            yield job, result


def open_executor(spec: ExecutorSpec, setup: WorkerSetup, engine: Engine, store_url: str) -> EpisodeExecutor:
    """The executor `spec` names, ready to run; Ray's failures to connect are one-line ClusterErrors."""
    if spec.kind == "ray":
        from cbfsac_cli.runtime.execution.ray_executor import RayExecutor

        return RayExecutor(setup, spec.workers, spec.ray_address, engine, store_url)
    return LocalExecutor(setup, spec.workers, engine)
