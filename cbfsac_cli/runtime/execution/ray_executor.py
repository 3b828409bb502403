"""Episodes on a Ray cluster (`--executor ray`): the sibling of the local worker pool behind runtime.execution.executor.

Each episode is a Ray task of one CPU. The worker process that runs it keeps what the pool's workers keep
between episodes (an EpisodeWorker: configs, runners with their PyBullet clients, SAC agents) and, when the
store is a server, its own store engine, made there from the URL (engines never travel: a pickled pool of
connections is a bug waiting to happen); Ray reuses worker processes, so these live for the command. The
run's setup (configs, policy weights) is put in Ray's object store once and fetched by a worker the first
time it runs an episode of this command. As many episodes are in flight as --workers (default: the cluster's
CPUs), one more submitted as each finishes, so results stream back to the progress display as locally.

Ctrl-C cancels the episodes in flight (force: their worker processes end, an open transaction rolls back);
the finished ones are in the store and `--resume` runs the rest. This module imports Ray only inside
functions: it is imported only for --executor ray, and on the workers.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import socket
import threading
import uuid
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future
from typing import Any

from sqlalchemy.engine import Engine

from cbfsac_cli import __version__
from cbfsac_cli.errors import CbfsacError, ClusterError, UsageError
from cbfsac_cli.runtime.episode.loop import EpisodeResult
from cbfsac_cli.runtime.execution.pool import EpisodeWorker, Job, WorkerSetup
from cbfsac_cli.runtime.execution.recording import record
from cbfsac_cli.runtime.execution.streaming import stream_results
from cbfsac_cli.store import episodes as episode_store
from cbfsac_cli.store.engine import make_engine, parse_url, user_errors

#: [s] How long the cluster's address may take to accept a TCP connection before it is called unreachable.
CONNECT_TIMEOUT_S = 5.0
_START_HINT = "start the head there (`ray start --head --port=6379`) or fix --ray-address / RAY_ADDRESS"


# ------------------------------------------------------------------------------------------ the driver side
def check_address_form(address: str) -> tuple[str, int] | None:
    """(host, port) of a --ray-address / RAY_ADDRESS, None for `auto`; UsageError for anything else."""
    if address == "auto":
        return None
    if address.startswith("ray://"):
        raise UsageError(f"--ray-address {address}: Ray Client addresses (ray://) need ray[client]; give the "
                         "head's address HOST:PORT (the --port of `ray start --head`, 6379 by default)")
    host, _, port = address.rpartition(":")
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise UsageError(f"--ray-address {address!r} (or RAY_ADDRESS): expected HOST:PORT of the Ray head "
                         "(e.g. 10.0.0.5:6379) or auto (the cluster `ray start` started on this machine)")
    return host.strip("[]"), int(port)


def _check_address(address: str) -> None:
    """A one-line ClusterError for an address nothing answers on, before Ray retries it for a minute."""
    where = check_address_form(address)
    if where is None:
        return
    host, port = where
    try:
        socket.create_connection((host, port), timeout=CONNECT_TIMEOUT_S).close()
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        if isinstance(exc, TimeoutError | socket.timeout):
            reason = f"no answer within {CONNECT_TIMEOUT_S:g} s"
        raise ClusterError(f"cannot reach the Ray cluster at {address}: {reason}; {_START_HINT}") from None


def _one_line(exc: BaseException) -> str:
    lines = [line.strip() for line in str(exc).strip().splitlines() if line.strip()]
    return lines[0] if lines else type(exc).__name__


def connect(ray: Any, address: str | None, workers: int | None) -> None:
    """ray.init: on `address` (a cluster), else a private instance on this machine with `workers` CPUs (all
    of its cores by default) that ends with the command. Ray's SIGTERM handler (sys.exit) is put back to the
    command's own, so SIGTERM still ends a run the way Ctrl-C does."""
    previous = signal.getsignal(signal.SIGTERM)
    quiet = {"logging_level": logging.WARNING, "log_to_driver": False}
    try:
        if address is None:
            ray.init(address="local", num_cpus=workers or os.cpu_count() or 1, include_dashboard=False, **quiet)
            return
        _check_address(address)
        try:
            ray.init(address=address, **quiet)
        except Exception as exc:  # ConnectionError, a version mismatch, a token the cluster refuses...
            hint = ("copy the head's token (`ray get-auth-token` there) to ~/.ray/auth_token here, or point "
                    "RAY_AUTH_TOKEN_PATH at it" if "token" in str(exc).lower() else _START_HINT)
            raise ClusterError(f"cannot use the Ray cluster at {address}: {_one_line(exc)}; {hint}") from None
    finally:
        if threading.current_thread() is threading.main_thread() and previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _from_task(ray: Any, exc: BaseException) -> BaseException:
    """The error to report for a failed episode task: the worker's own one-line error (a store problem, a
    version mismatch), a node without cbfsac, or a worker or node that died."""
    cause = getattr(exc, "cause", None)
    if isinstance(cause, CbfsacError):
        return cause
    text = str(exc)
    if "No module named 'cbfsac_cli" in text:
        return ClusterError("a Ray worker cannot import cbfsac_cli: install cbfsac (this version, "
                            f"{__version__}, with its [ray] extra) on every node of the cluster")
    if isinstance(exc, ray.exceptions.RayTaskError):
        return exc  # a bug in an episode: keep its traceback
    return ClusterError(f"a Ray worker running an episode was lost ({_one_line(exc)}): finished episodes are "
                        "kept; rerun the same command with --resume")


class RayExecutor:
    """Episodes as Ray tasks (see the module's docstring); a context manager, `run` may be called many times."""

    def __init__(self, setup: WorkerSetup, workers: int | None, address: str | None, engine: Engine,
                 store_url: str) -> None:
        import ray

        if setup.gui:
            raise UsageError("--gui opens a window in this process: use --executor local --workers 1")
        self._ray = ray
        connect(ray, address, workers)
        cpus = int(ray.cluster_resources().get("CPU", 0))
        if cpus < 1:
            self.close()
            raise ClusterError(f"the Ray cluster at {address or 'this machine'} has no CPU to run episodes on")
        self.workers = workers or cpus
        self._engine = engine
        # Workers record episodes themselves into a server every node reaches; a SQLite file is on this
        # machine only, so its episodes come back here to be recorded.
        self._store_url = store_url if parse_url(store_url).get_backend_name() != "sqlite" else None
        self._setup = [ray.put(setup)]  # in a list: Ray would fetch a bare ref for every task
        self._setup_key = uuid.uuid4().hex
        # A task whose worker or node died runs again (episode.retries); an episode's own error does not.
        self._task = ray.remote(num_cpus=1, max_retries=setup.retries, retry_exceptions=False)(run_episode)
        self._refs: dict[Future[EpisodeResult], Any] = {}

    def __enter__(self) -> RayExecutor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Cancel what is still in flight and disconnect (a private instance stops) (idempotent)."""
        for future in list(self._refs):
            self._cancel(future)
        if self._ray.is_initialized():
            self._ray.shutdown()

    def _cancel(self, future: Future[EpisodeResult]) -> None:
        ref = self._refs.pop(future, None)
        if ref is not None:
            with contextlib.suppress(Exception):  # already finished, or the cluster is gone
                self._ray.cancel(ref, force=True)

    def run(self, jobs: Iterable[Job], ordered: bool = False, record_into: int | None = None,
            ready: Callable[[], bool] | None = None) -> Iterator[tuple[Job, EpisodeResult]]:
        in_workers = record_into is not None and not ordered and self._store_url is not None
        url, run_id = (self._store_url, record_into) if in_workers else (None, None)

        def submit(job: Job) -> Future[EpisodeResult]:
            for done in [f for f in self._refs if f.done()]:
                del self._refs[done]
            ref = self._task.remote(self._setup, self._setup_key, job, url, run_id, __version__)
            future = ref.future()
            self._refs[future] = ref
            return future

        try:
            for job, result in stream_results(submit, self.workers, iter(jobs), ordered, self._cancel,
                                              ready=ready):
                if record_into is not None and not in_workers:
                    record(self._engine, record_into, result)
                yield job, result
        except self._ray.exceptions.RayError as exc:
            raise _from_task(self._ray, exc) from None


# ------------------------------------------------------------------------------------------ the worker side
#: Per worker process: the EpisodeWorker of the command being served (by setup key), store engines by URL.
_WORKERS: dict[str, EpisodeWorker] = {}
_ENGINES: dict[str, Engine] = {}


def _episode_worker(setup_box: list[Any], setup_key: str) -> EpisodeWorker:
    worker = _WORKERS.get(setup_key)
    if worker is None:
        import ray
        import torch

        torch.set_num_threads(1)  # one core per episode: the cluster is the parallelism
        for previous in _WORKERS.values():  # a worker process serves one command at a time
            previous.close()
        _WORKERS.clear()
        worker = _WORKERS[setup_key] = EpisodeWorker(ray.get(setup_box[0]))
    return worker


def run_episode(setup_box: list[Any], setup_key: str, job: Job, store_url: str | None, run_id: int | None,
                driver_version: str) -> EpisodeResult:
    """One episode in a Ray worker; with a store URL it is recorded here (the result then comes back without
    its transitions and trace, which are in the store). A retried task (its first worker died) whose episode an
    earlier attempt recorded before dying returns that record instead of running it again."""
    if driver_version != __version__:
        raise ClusterError(f"the Ray worker on {socket.gethostname()} runs cbfsac {__version__}, the command "
                           f"{driver_version}: install the same cbfsac on every node")
    engine = None
    if store_url is not None:
        with user_errors(store_url):
            engine = _ENGINES.get(store_url) or _ENGINES.setdefault(store_url, make_engine(store_url))
            stored = episode_store.stored_meta(engine, int(run_id), job.key)  # type: ignore[arg-type]
        if stored is not None:
            return EpisodeResult(meta=stored, trace={}, transitions=None, reward_terms={})
    result = _episode_worker(setup_box, setup_key).run(job)
    if engine is None:
        return result
    with user_errors(store_url):  # type: ignore[arg-type]
        record(engine, int(run_id), result)  # type: ignore[arg-type]
    return EpisodeResult(meta=result.meta, trace={}, transitions=None, reward_terms=result.reward_terms)
