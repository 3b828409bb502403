"""Episodes kept in flight on an executor (the local pool, Ray) and handed back as they finish: one episode per
worker, none queued, a job made only when it can start; an episode lost with its worker submitted again.

Pure orchestration of concurrent Futures: no simulator, no store.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, wait
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from cbfsac_cli.runtime.episode.loop import EpisodeResult

#: A job of the executor's (pool.Job): only handed to `submit` and back, so any object (and no import of pool).
Job = Any

#: [s] how often a stream waiting on `ready` looks again (and at the episodes in flight).
READY_POLL_S = 0.05


class _Flight:
    """The episodes of one stream: in flight (future -> job index), their jobs until handed on, the finished
    ones not yet handed on, and how often each was run again."""

    def __init__(self, submit: Callable[[Job], Future[EpisodeResult]],
                 retry: Callable[[BaseException], bool] | None, retries: int) -> None:
        self.submit, self.retry, self.retries = submit, retry, retries
        self.pending: dict[Future[EpisodeResult], int] = {}
        self.running: dict[int, Job] = {}  # by job index, until handed on (a job may carry a policy's weights)
        self.finished: dict[int, EpisodeResult] = {}
        self.again: dict[int, int] = {}
        self.submitted = self.next_out = 0  # next_out: the next job index an ordered stream hands on

    def issue(self, job: Job) -> None:
        self.pending[self.submit(job)] = self.submitted
        self.running[self.submitted] = job
        self.submitted += 1

    def collect(self, timeout: float | None) -> None:
        """Wait up to `timeout` [s] (None: until one finishes) and settle what finished; a lost worker's episode
        (`retry` accepts its error) is submitted again, the same job (its seed: the same episode), up to
        `retries` times."""
        done, _ = wait(self.pending, timeout=timeout, return_when=FIRST_COMPLETED)
        for future in done:
            index = self.pending.pop(future)
            try:
                self.finished[index] = future.result()
            except Exception as exc:
                if self.retry is None or not self.retry(exc) or self.again.get(index, 0) >= self.retries:
                    raise
                self.again[index] = self.again.get(index, 0) + 1
                self.pending[self.submit(self.running[index])] = index

    def hand_on(self, ordered: bool) -> Iterator[tuple[Job, EpisodeResult]]:
        if ordered:
            while self.next_out in self.finished:
                yield self.running.pop(self.next_out), self.finished.pop(self.next_out)
                self.next_out += 1
        else:
            for index in sorted(self.finished):
                yield self.running.pop(index), self.finished.pop(index)

    def cancel(self, cancel: Callable[[Future[EpisodeResult]], None] | None) -> None:
        for future in self.pending:
            if cancel is None:
                future.cancel()
            else:
                cancel(future)


def stream_results(submit: Callable[[Job], Future[EpisodeResult]], capacity: int, jobs: Iterator[Job],
                   ordered: bool, cancel: Callable[[Future[EpisodeResult]], None] | None = None,
                   retry: Callable[[BaseException], bool] | None = None, retries: int = 0,
                   ready: Callable[[], bool] | None = None) -> Iterator[tuple[Job, EpisodeResult]]:
    """(job, result) of `capacity` episodes kept in flight through `submit` (any executor that hands back a
    concurrent Future: the process pool, Ray), as they finish or, when `ordered`, in job order. `cancel(future)`
    stops an episode still pending when the stream is closed (default: Future.cancel). An episode whose future
    fails with an error `retry` accepts (its worker was lost) is submitted again, up to `retries` times; beyond,
    or for any other error, the error is raised. ready: the next job is taken from `jobs` only while ready() holds
    and once every result finished so far was handed on (a job made from what the caller did with them: a
    collector's lag bound), results still being collected every READY_POLL_S meanwhile."""
    flight, exhausted = _Flight(submit, retry, retries), False

    def refill() -> None:
        # One episode per worker, none queued: a job is made when it can start, and Ctrl-C has only the
        # running episodes to stop. Without `ready`, refilled before results are handed on, so no worker waits
        # while the caller stores an episode (in waves of two, one idled behind the longer episode of each pair).
        nonlocal exhausted
        while not exhausted and len(flight.pending) < capacity:
            if ready is not None and (any(f.done() for f in flight.pending) or (flight.finished and not ordered)
                                      or not ready()):
                return
            job = next(jobs, None)
            if job is None:
                exhausted = True
                return
            flight.issue(job)

    try:
        refill()
        while flight.pending or flight.finished or not exhausted:
            if flight.pending:
                flight.collect(None if ready is None else READY_POLL_S)
                if ready is None:
                    refill()
            yield from flight.hand_on(ordered)
            if ready is not None:
                refill()
                if not flight.pending and not exhausted:
                    time.sleep(READY_POLL_S)  # nothing in flight: waiting on ready()
            elif not flight.pending and not flight.finished:
                break
    finally:
        flight.cancel(cancel)


def when_ready(jobs: Iterable[Any], ready: Callable[[], bool] | None) -> Iterator[Any]:
    """The jobs, each taken only once ready() holds (as they come without a `ready`): the one-worker path."""
    if ready is None:
        yield from jobs
        return
    jobs = iter(jobs)
    while True:
        while not ready():
            time.sleep(READY_POLL_S)
        job = next(jobs, None)
        if job is None:
            return
        yield job
