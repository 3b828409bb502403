"""Running many episodes: in-process or across worker processes, each with its own PyBullet client.

The parent process is the only one that touches the store: workers return EpisodeResults, the parent records
each in one transaction as it arrives, so an interruption keeps every finished episode.
"""

from __future__ import annotations

import multiprocessing as mp
import zlib
from collections.abc import Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cbfsac_cli.config import Config, load_config
from cbfsac_cli.geometry.world import World
from cbfsac_cli.runtime import params
from cbfsac_cli.runtime.alpha_sources import AlphaSchedule, FixedAlpha, SacAlpha
from cbfsac_cli.runtime.controllers import make_controller
from cbfsac_cli.runtime.episode import EpisodeResult, EpisodeRunner, EpisodeSpec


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
    """What every worker needs: how to resolve the config per robot, and the policy weights by version."""

    config_files: tuple[Path, ...]
    overrides: tuple[str, ...]
    policies: dict[int, bytes]
    gui: bool = False


class EpisodeWorker:
    """Runs Jobs in the current process; caches configs, runners and agents between episodes."""

    def __init__(self, setup: WorkerSetup) -> None:
        self.setup = setup
        self._configs: dict[str, Config] = {}
        self._agents: dict[int, object] = {}
        self._runners: dict[str, EpisodeRunner] = {}  # per robot: each keeps its last world's simulator

    def close(self) -> None:
        """Release the runners' simulators (idempotent)."""
        for runner in self._runners.values():
            runner.close()
        self._runners.clear()

    def config(self, robot: str) -> Config:
        if robot not in self._configs:
            self._configs[robot] = load_config(list(self.setup.config_files), list(self.setup.overrides),
                                               robot=robot)
        return self._configs[robot]

    def _agent(self, version: int, blob: bytes | None):  # noqa: ANN202 - SACAgent, imported lazily (torch)
        if version not in self._agents:
            from cbfsac_cli.rl.sac import SACAgent

            if len(self._agents) >= 4:  # collection moves on to newer versions: keep the few in use
                self._agents.pop(next(iter(self._agents)))
            self._agents[version] = SACAgent.from_bytes(blob if blob is not None else self.setup.policies[version])
        return self._agents[version]

    def alpha_schedule(self, job: Job, cfg: Config) -> AlphaSchedule:
        if job.cbf == "none" or job.controller == "dwa":
            return FixedAlpha(None)
        if job.cbf == "const":
            value = job.alpha if job.alpha is not None else cfg.alpha_bounds(job.controller).alpha_const
            return FixedAlpha(value)
        if job.cbf == "schedule":
            return FixedAlpha(None, schedule=params.contact_time_schedule(cfg, job.controller))
        agent = self._agent(job.policy_version, job.policy_blob) if job.policy_version is not None else None
        rng = np.random.default_rng(job.seed)
        return SacAlpha(agent, params.alpha_bounds(cfg, job.controller), job.explore, rng)  # type: ignore[arg-type]

    def run(self, job: Job) -> EpisodeResult:
        cfg = self.config(job.robot)
        if job.robot not in self._runners:
            self._runners[job.robot] = EpisodeRunner(cfg, gui=self.setup.gui)
        runner = self._runners[job.robot]
        spec = EpisodeSpec(world=job.world, controller=job.controller, cbf=job.cbf, seed=job.seed, trial=job.trial,
                           alpha=job.alpha, policy_version=job.policy_version)
        return runner.run(spec, make_controller(job.controller, cfg), self.alpha_schedule(job, cfg))


_WORKER: EpisodeWorker | None = None


def _init_worker(setup: WorkerSetup) -> None:
    global _WORKER
    import torch

    torch.set_num_threads(1)  # one core per worker: the pool is the parallelism
    _WORKER = EpisodeWorker(setup)


def _run_in_worker(job: Job) -> EpisodeResult:
    assert _WORKER is not None
    return _WORKER.run(job)


def run_jobs(jobs: Sequence[Job], setup: WorkerSetup, workers: int) -> Iterator[tuple[Job, EpisodeResult]]:
    """Yield (job, result) as episodes finish. workers == 1 runs in this process (and allows --gui).

    Closing the generator (or an exception such as KeyboardInterrupt) cancels the episodes not yet started.
    """
    if workers <= 1:
        worker = EpisodeWorker(setup)
        try:
            for job in jobs:
                yield job, worker.run(job)
        finally:
            worker.close()
        return
    ctx = mp.get_context("spawn")  # a clean interpreter: no inherited PyBullet client, DB handle or torch threads
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker, initargs=(setup,))
    try:
        pending: dict[Future[EpisodeResult], Job] = {}
        queue = list(jobs)
        queue.reverse()
        while queue or pending:
            while queue and len(pending) < 2 * workers:  # a short queue: cancelling on Ctrl-C is quick
                job = queue.pop()
                pending[pool.submit(_run_in_worker, job)] = job
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                job = pending.pop(future)
                yield job, future.result()
    finally:
        pool.shutdown(wait=False, cancel_futures=True)

