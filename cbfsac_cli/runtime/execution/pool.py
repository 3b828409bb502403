"""Running many episodes: in-process or across worker processes, each with its own PyBullet client.

The parent process is the only one that touches the store: workers return EpisodeResults, the parent records
each in one transaction as it arrives, so an interruption keeps every finished episode.
"""

from __future__ import annotations

import functools
import os
import threading
import time
import zlib
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field

import numpy as np

from cbfsac_cli.config import Config
from cbfsac_cli.geometry.world import World
from cbfsac_cli.modes import CbfMode
from cbfsac_cli.runtime import params
from cbfsac_cli.runtime.episode.alpha_sources import AlphaSource
from cbfsac_cli.runtime.episode.loop import EpisodeResult, EpisodeRunner, EpisodeSpec
from cbfsac_cli.runtime.execution.streaming import stream_results, when_ready
from cbfsac_cli.runtime.execution.worker_start import (
    killed_with_parent,
    prepare_workers,
    sigint_ignored,
    worker_context,
)


@dataclass(frozen=True)
class Job:
    """One episode to run. robot: profile name; alpha: constant alpha (cbf const); explore: sample the SAC policy
    (collection) instead of its mean; policy: key into the worker's policy blobs (None: random when exploring)."""

    world: World
    controller: str
    cbf: str
    trial: int
    seed: int
    robot: str = "jackal"
    alpha: float | None = None
    policy_version: int | None = None
    explore: bool = False
    # Weights of policy_version when the workers were not given them at start (collection publishes new ones).
    policy_blob: bytes | None = field(default=None, compare=False, repr=False)
    # When the command issued it [s since the epoch], kept in the episode's extra with the time it finished: what
    # a collector's lag is checked against (the episodes finished before it was issued).
    issued_at: float | None = field(default=None, compare=False)

    @property
    def key(self) -> tuple[str, int, str, str, str, int]:
        """What makes an episode unique inside a run (resume skips keys already recorded)."""
        return (self.world.set_name, self.world.world_id, self.controller, self.cbf, self.robot, self.trial)


def episode_seed(base_seed: int, world: World, trial: int) -> int:
    """A seed per (world, trial), the same for every controller so all rows of a table face the same draws."""
    words = [int(base_seed) & 0xFFFFFFFF, zlib.crc32(world.set_name.encode()), world.world_id, trial]
    return int(np.random.SeedSequence(words).generate_state(1)[0] & 0x7FFFFFFF)


@dataclass(frozen=True)
class WorkerSetup:
    """What every worker needs: the run's config per robot profile, resolved once by the parent and handed over
    whole (a worker never reads a config file: rewriting an overlay during a run changed its episodes while the
    run's stored config still showed the old values), and the policy weights by version."""

    configs: Mapping[str, Config]
    policies: dict[int, bytes] = field(default_factory=dict)
    gui: bool = False

    @property
    def retries(self) -> int:
        """episode.retries of the run (the same for every robot profile of it: one command, one config)."""
        return max(params.episode_retries(cfg) for cfg in self.configs.values())

    @classmethod
    def of(cls, cfg: Config, policies: Mapping[int, bytes] | None = None, gui: bool = False) -> WorkerSetup:
        """The setup of a run on one robot profile (robot.name)."""
        return cls(configs={params.robot_name(cfg): cfg}, policies=dict(policies or {}), gui=gui)


class EpisodeWorker:
    """Runs Jobs in the current process; caches configs, runners and agents between episodes."""

    def __init__(self, setup: WorkerSetup) -> None:
        self.setup = setup
        self._agents: dict[int, object] = {}
        self._runners: dict[str, EpisodeRunner] = {}  # per robot: each keeps its last world's simulator

    def close(self) -> None:
        """Release the runners' simulators (idempotent)."""
        for runner in self._runners.values():
            runner.close()
        self._runners.clear()

    def config(self, robot: str) -> Config:
        try:
            return self.setup.configs[robot]
        except KeyError:
            raise ValueError(f"no config was resolved for robot {robot!r} (this run has "
                             f"{', '.join(sorted(self.setup.configs)) or 'none'})") from None

    def _agent(self, version: int, blob: bytes | None):  # noqa: ANN202 - SACAgent, imported lazily (torch)
        if version not in self._agents:
            from cbfsac_cli.rl.sac import SACAgent

            if len(self._agents) >= 4:  # collection moves on to newer versions: keep the few in use
                self._agents.pop(next(iter(self._agents)))
            self._agents[version] = SACAgent.from_bytes(blob if blob is not None else self.setup.policies[version])
        return self._agents[version]

    def alpha_schedule(self, job: Job, cfg: Config) -> AlphaSource:
        agent = (self._agent(job.policy_version, job.policy_blob)
                 if job.cbf == CbfMode.sac and job.policy_version is not None else None)
        return params.alpha_source(cfg, job.controller, job.cbf, alpha=job.alpha, agent=agent,  # type: ignore[arg-type]
                                   explore=job.explore, rng=np.random.default_rng(job.seed))

    def run(self, job: Job) -> EpisodeResult:
        cfg = self.config(job.robot)
        if job.robot not in self._runners:
            self._runners[job.robot] = EpisodeRunner(functools.partial(params.episode_params, cfg), gui=self.setup.gui)
        runner = self._runners[job.robot]
        spec = EpisodeSpec(world=job.world, controller=job.controller, cbf=job.cbf, seed=job.seed, trial=job.trial,
                           alpha=job.alpha, policy_version=job.policy_version)
        result = runner.run(spec, params.make_controller(job.controller, cfg), self.alpha_schedule(job, cfg))
        if job.issued_at is not None:  # and when it finished here (this machine's clock): a collector's lag check
            result.meta["extra"].update(issued_at=job.issued_at, finished_at=time.time())  # type: ignore[union-attr]
        return result


_WORKER: EpisodeWorker | None = None
#: [s]: how often a worker checks that the process that started it is still alive.
PARENT_POLL_S = 0.5


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # a process of another user holds the pid
        return True
    return True


def die_with_parent(parent: int) -> None:
    """End this process when the process that started the pool (pid `parent`, passed in: the worker may start
    after its death) dies, even by kill -9, which runs no cleanup in it: on Linux the kernel sends SIGKILL when
    this process's own parent dies (prctl PR_SET_PDEATHSIG; a fork server, the parent of forked workers, exits
    when the pool's process does); everywhere a daemon thread also exits once `parent` is gone or this process
    was re-parented. Without it a killed `--workers 2` parent left both workers alive, 300 MB each, some still
    simulating at full CPU."""
    killed_with_parent()  # where it cannot, the watchdog below still ends it
    direct = os.getppid()

    def watch() -> None:
        while os.getppid() == direct and _alive(parent):
            time.sleep(PARENT_POLL_S)
        os._exit(1)

    threading.Thread(target=watch, name="die-with-parent", daemon=True).start()
    if not _alive(parent):  # died before the prctl
        os._exit(1)


def _init_worker(setup: WorkerSetup, parent: int) -> None:
    global _WORKER
    die_with_parent(parent)
    # A Ctrl-C during set-up is the command's to report (the executor logged each worker's traceback); the
    # worker then ends with the command (die_with_parent).
    with sigint_ignored():
        import torch

        torch.set_num_threads(1)  # one core per worker: the pool is the parallelism
        _WORKER = EpisodeWorker(setup)


def _run_in_worker(job: Job) -> EpisodeResult:
    assert _WORKER is not None
    return _WORKER.run(job)


class WorkerPool:
    """Worker processes kept for a whole command (a pool per wave cost more than it saved: 8 collect episodes
    took 23.3 s with two workers, 7.8 s with one), each with its own PyBullet client, forked from the fork server
    (runtime.execution.worker_start). workers == 1 runs in this process (and allows --gui). Use as a context
    manager; `run` may be called many times."""

    def __init__(self, setup: WorkerSetup, workers: int) -> None:
        self.setup, self.workers = setup, max(1, int(workers))
        self._local: EpisodeWorker | None = None
        self._pool: ProcessPoolExecutor | None = None
        if self.workers > 1:
            prepare_workers()  # a no-op when the command started it already

    def __enter__(self) -> WorkerPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Release the workers (idempotent): episodes not yet started are cancelled."""
        if self._local is not None:
            self._local.close()
            self._local = None
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = None

    def run(self, jobs: Iterable[Job], ordered: bool = False,
            ready: Callable[[], bool] | None = None) -> Iterator[tuple[Job, EpisodeResult]]:
        """Yield (job, result) as episodes finish, or in the jobs' order when `ordered` (what a learner fed from
        the results needs to be reproducible). `jobs` is read lazily, one job as a worker frees up, so a job made
        by a generator is made when its episode starts (a collector following `latest` picks the version then).
        Closing the generator (or an exception such as KeyboardInterrupt) cancels the episodes of this call not
        yet started."""
        if self.workers == 1:
            if self._local is None:
                self._local = EpisodeWorker(self.setup)
            for job in when_ready(jobs, ready):
                yield job, self._local.run(job)
            return
        yield from stream_results(self._submit, self.workers, iter(jobs), ordered,
                                  retry=lambda exc: isinstance(exc, BrokenProcessPool), retries=self.setup.retries,
                                  ready=ready)

    def _submit(self, job: Job) -> Future[EpisodeResult]:
        """The episode on a worker; a pool that lost a worker (killed, out of memory) is replaced first: every
        episode it was running then comes back BrokenProcessPool, and stream_results runs them again."""
        for _ in range(2):
            if self._pool is None:
                self._pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=worker_context(),
                                                 initializer=_init_worker, initargs=(self.setup, os.getpid()))
            try:
                return self._pool.submit(_run_in_worker, job)
            except BrokenProcessPool:
                self._pool.shutdown(wait=False, cancel_futures=True)
                self._pool = None
        raise BrokenProcessPool("the worker processes could not be started again")


def run_jobs(jobs: Sequence[Job], setup: WorkerSetup, workers: int,
             ordered: bool = False) -> Iterator[tuple[Job, EpisodeResult]]:
    """`WorkerPool.run` on a pool of its own for these jobs only."""
    with WorkerPool(setup, workers) as pool:
        yield from pool.run(jobs, ordered)
