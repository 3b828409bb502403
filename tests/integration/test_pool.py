"""The worker pool: workers die with their parent (kill -9 of a `--workers 2` process leaves none behind), use
the config the run resolved at its start (never a file rewritten since), and yield in job order on request."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

PARENT = textwrap.dedent("""
    from cbfsac_cli import worldset
    from cbfsac_cli.config import load_config
    from cbfsac_cli.runtime.execution.pool import Job, WorkerSetup, run_jobs

    worlds = worldset.load_project_worlds()[:6]
    jobs = [Job(world=w, controller="mpc", cbf="none", trial=0, seed=w.world_id) for w in worlds]
    setup = WorkerSetup.of(load_config())
    for _ in run_jobs(jobs, setup, 2):
        pass
""")


def _processes() -> dict[int, tuple[int, bytes]]:
    """pid -> (parent pid, command line) of every process, from /proc."""
    found = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            cmdline = (entry / "cmdline").read_bytes()
        except OSError:
            continue
        found[int(entry.name)] = (int(stat.rsplit(")", 1)[1].split()[1]), cmdline)
    return found


def _descendants(pid: int) -> list[int]:
    """Every process below pid: the fork server and the workers it forked, a resource tracker."""
    table, found, frontier = _processes(), [], [pid]
    while frontier:
        parent = frontier.pop()
        kids = [p for p, (ppid, _) in table.items() if ppid == parent]
        found += kids
        frontier += kids
    return found


def _children(pid: int) -> list[int]:
    """The pool's workers below pid: forked by its fork server (or, without one, spawned by pid itself)."""
    table = _processes()
    servers = {p for p, (ppid, cmd) in table.items() if ppid == pid and b"forkserver" in cmd}
    return [p for p, (ppid, cmd) in table.items()
            if ppid in servers or (ppid == pid and b"spawn_main" in cmd)]


def _alive(pid: int) -> bool:
    """Running (not gone, not a zombie waiting for a reaper)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state not in ("Z", "X")


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc to find the workers")
def test_kill_9_of_the_parent_ends_its_pool_workers() -> None:
    parent = subprocess.Popen([sys.executable, "-c", PARENT], cwd=ROOT, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    below: list[int] = []
    try:
        deadline = time.monotonic() + 60
        workers: list[int] = []
        while len(workers) < 2 and time.monotonic() < deadline and parent.poll() is None:
            time.sleep(0.2)
            workers = _children(parent.pid)
        assert len(workers) == 2, "the pool never started its two workers"
        time.sleep(2.0)  # into their first episodes
        below = _descendants(parent.pid)  # the workers, their fork server, a resource tracker
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait(timeout=10)
        deadline = time.monotonic() + 5.0
        while any(_alive(p) for p in below) and time.monotonic() < deadline:
            time.sleep(0.1)
        left = {p: _processes().get(p, (0, b""))[1][:80] for p in below if _alive(p)}
        assert not left, f"processes {left} outlived their killed parent"
    finally:
        if parent.poll() is None:
            parent.kill()
        for p in below or _children(parent.pid):
            with contextlib.suppress(OSError):
                os.kill(p, signal.SIGKILL)


def _jobs(n: int) -> list:
    from cbfsac_cli import worldset
    from cbfsac_cli.runtime.execution.pool import Job

    return [Job(world=w, controller="mpc", cbf="none", trial=0, seed=w.world_id)
            for w in worldset.load_project_worlds()[:n]]


def test_workers_use_the_config_resolved_at_the_start_not_the_file_now(tmp_path: Path) -> None:
    from cbfsac_cli.config import load_config
    from cbfsac_cli.runtime.execution.pool import WorkerSetup, run_jobs

    overlay = tmp_path / "overlay.toml"
    overlay.write_text("[episode]\ntimeout_s = 30.0\n")
    setup = WorkerSetup.of(load_config([overlay]))
    overlay.write_text("[episode]\ntimeout_s = 0.5\n")  # edited while the run goes on
    results = [result for _, result in run_jobs(_jobs(2), setup, 2)]
    assert all(r.meta["sim_time"] > 0.5 for r in results), [r.meta["sim_time"] for r in results]


def test_ordered_runs_yield_in_job_order_with_two_workers() -> None:
    from cbfsac_cli.config import load_config
    from cbfsac_cli.runtime.execution.pool import WorkerPool, WorkerSetup

    jobs = _jobs(5)
    with WorkerPool(WorkerSetup.of(load_config(overrides=["episode.timeout_s=3.0"])), 2) as pool:
        first = [job.world.world_id for job, _ in pool.run(jobs, ordered=True)]
        again = [job.world.world_id for job, _ in pool.run(jobs[::-1], ordered=True)]  # the same pool, reused
    assert first == [j.world.world_id for j in jobs] and again == first[::-1]


def test_jobs_are_read_as_workers_free_up_not_all_at_once() -> None:
    """A collector following `latest` makes each job when its episode can start (the version it acts with is
    read then): the pool must not drain the job generator ahead of its workers."""
    from cbfsac_cli.config import load_config
    from cbfsac_cli.runtime.execution.pool import WorkerPool, WorkerSetup

    jobs, pulled = _jobs(6), []

    def make() -> object:
        for i, job in enumerate(jobs):
            pulled.append(i)
            yield job

    with WorkerPool(WorkerSetup.of(load_config(overrides=["episode.timeout_s=3.0"])), 2) as pool:
        stream = pool.run(make(), ordered=True)
        next(stream)
        at_first_result = len(pulled)
        rest = [job.world.world_id for job, _ in stream]
    assert at_first_result < len(jobs), "the pool read every job before the first episode ended"
    assert rest == [j.world.world_id for j in jobs[1:]] and len(pulled) == len(jobs)


def test_an_episode_lost_with_its_worker_runs_again_and_every_job_comes_back_once() -> None:
    from cbfsac_cli import worldset
    from cbfsac_cli.config import load_config
    from cbfsac_cli.runtime.execution.pool import Job, WorkerPool, WorkerSetup

    worlds = worldset.load_project_worlds()[:5]
    jobs = [Job(world=w, controller="pd", cbf="const", trial=0, seed=w.world_id) for w in worlds]
    with WorkerPool(WorkerSetup.of(load_config()), 2) as pool:
        reference = {job.key: result.meta["outcome"] for job, result in pool.run(list(jobs[:2]))}
        submit, submitted = pool._submit, []  # noqa: SLF001 - counting what the pool runs
        pool._submit = lambda job: submitted.append(job.key) or submit(job)  # noqa: SLF001
        seen, killed = [], False
        for job, result in pool.run(jobs):
            seen.append((job.key, result.meta["outcome"]))
            if not killed:  # an episode is running on the other worker: kill one worker mid-episode
                victim = next(iter(pool._pool._processes))  # noqa: SLF001 - the test reaches into the pool
                os.kill(victim, signal.SIGKILL)
                killed = True
    assert killed and sorted(k for k, _ in seen) == sorted(j.key for j in jobs)  # each job once
    assert len(submitted) > len(jobs)  # the lost ones ran again
    assert all(dict(seen)[key] == outcome for key, outcome in reference.items())  # the same episode again


def test_a_worker_lost_more_often_than_episode_retries_fails_the_run() -> None:
    from concurrent.futures import Future
    from concurrent.futures.process import BrokenProcessPool

    from cbfsac_cli.runtime.execution.streaming import stream_results

    submitted = []

    def submit(job: object) -> Future:
        submitted.append(job)
        future: Future = Future()
        future.set_exception(BrokenProcessPool("a worker died"))
        return future

    with pytest.raises(BrokenProcessPool):
        list(stream_results(submit, 1, iter(["job"]), False, retry=lambda e: isinstance(e, BrokenProcessPool),
                            retries=2))
    assert submitted == ["job"] * 3  # the first run and two more
