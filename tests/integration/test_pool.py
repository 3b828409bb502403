"""The worker pool: workers die with their parent (kill -9 of a `--workers 2` process leaves none behind), use
the config the run resolved at its start (never a file rewritten since), and yield in job order on request."""

from __future__ import annotations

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
    from cbfsac_cli.runtime.pool import Job, WorkerSetup, run_jobs

    worlds = worldset.load_project_worlds()[:6]
    jobs = [Job(world=w, controller="mpc", cbf="none", trial=0, seed=w.world_id) for w in worlds]
    setup = WorkerSetup.of(load_config())
    for _ in run_jobs(jobs, setup, 2):
        pass
""")


def _children(pid: int) -> list[int]:
    """Pool workers (spawned interpreters) whose parent is pid, from /proc."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            cmdline = (entry / "cmdline").read_bytes()
        except OSError:
            continue
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        if ppid == pid and b"spawn_main" in cmdline:
            found.append(int(entry.name))
    return found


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
    try:
        deadline = time.monotonic() + 60
        workers: list[int] = []
        while len(workers) < 2 and time.monotonic() < deadline and parent.poll() is None:
            time.sleep(0.2)
            workers = _children(parent.pid)
        assert len(workers) == 2, "the pool never started its two workers"
        time.sleep(2.0)  # into their first episodes
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait(timeout=10)
        deadline = time.monotonic() + 5.0
        while any(_alive(w) for w in workers) and time.monotonic() < deadline:
            time.sleep(0.1)
        left = [w for w in workers if _alive(w)]
        assert not left, f"workers {left} outlived their killed parent"
    finally:
        if parent.poll() is None:
            parent.kill()
        for w in _children(parent.pid):
            os.kill(w, signal.SIGKILL)


def _jobs(n: int) -> list:
    from cbfsac_cli import worldset
    from cbfsac_cli.runtime.pool import Job

    return [Job(world=w, controller="mpc", cbf="none", trial=0, seed=w.world_id)
            for w in worldset.load_project_worlds()[:n]]


def test_workers_use_the_config_resolved_at_the_start_not_the_file_now(tmp_path: Path) -> None:
    from cbfsac_cli.config import load_config
    from cbfsac_cli.runtime.pool import WorkerSetup, run_jobs

    overlay = tmp_path / "overlay.toml"
    overlay.write_text("[episode]\ntimeout_s = 30.0\n")
    setup = WorkerSetup.of(load_config([overlay]))
    overlay.write_text("[episode]\ntimeout_s = 0.5\n")  # edited while the run goes on
    results = [result for _, result in run_jobs(_jobs(2), setup, 2)]
    assert all(r.meta["sim_time"] > 0.5 for r in results), [r.meta["sim_time"] for r in results]


def test_ordered_runs_yield_in_job_order_with_two_workers() -> None:
    from cbfsac_cli.config import load_config
    from cbfsac_cli.runtime.pool import WorkerPool, WorkerSetup

    jobs = _jobs(5)
    with WorkerPool(WorkerSetup.of(load_config(overrides=["episode.timeout_s=3.0"])), 2) as pool:
        first = [job.world.world_id for job, _ in pool.run(jobs, ordered=True)]
        again = [job.world.world_id for job, _ in pool.run(jobs[::-1], ordered=True)]  # the same pool, reused
    assert first == [j.world.world_id for j in jobs] and again == first[::-1]
