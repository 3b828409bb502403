"""--executor ray: episodes on a Ray cluster of two nodes started here (tests/conftest.py), the same episodes as
local worker processes for the same seeds, recorded by the workers themselves into a PostgreSQL store,
Ctrl-C cancelling what is in flight and --resume finishing the run; a cluster that cannot be reached is one
line. The commands run as subprocesses, as a user runs them (ray.init is for a process's whole life)."""

from __future__ import annotations

import functools
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from sqlalchemy import func, select
from typer.testing import CliRunner

from cbfsac_cli.cli.main import app
from cbfsac_cli.store import episodes_frame, load_trace, make_engine
from cbfsac_cli.store.models import Episode, Run, Transition
from devtools.local_services import free_port

pytest.importorskip("ray", reason="ray is not installed (pip install 'cbfsac[ray]')")
pytestmark = pytest.mark.timeout(600)

SHORT = ["--set", "episode.timeout_s=4.0"]
#: The columns an episode's outcome is made of (not its id, run, wall time or solve times).
SAME = ["world_set", "world_id", "controller", "cbf_mode", "robot", "trial", "seed", "outcome", "steps", "sim_time",
        "path_length", "min_clearance", "barn_score", "interventions", "infeasible"]


def _cbfsac(url: str, *args: str, env: dict[str, str] | None = None,
            timeout: float = 300) -> subprocess.CompletedProcess:
    done = subprocess.run([sys.executable, "-m", "cbfsac_cli", "--db", url, *SHORT, *args], capture_output=True,
                          text=True, env=env, timeout=timeout)
    assert "Traceback" not in done.stderr, done.stderr[-3000:]
    return done


def _stored(engine) -> int:  # noqa: ANN001 - an Engine
    """Episodes in the store so far (0 while the command is still creating it)."""
    try:
        with engine.connect() as conn:
            return int(conn.execute(select(func.count()).select_from(Episode)).scalar_one())
    except Exception:  # noqa: BLE001 - the store is created by the command
        return 0


def _episodes(url: str, run_id: int):  # noqa: ANN202 - a DataFrame
    return episodes_frame(make_engine(url), [run_id]).sort_values(["world_id", "trial"]).reset_index(drop=True)


def test_the_same_seeds_give_the_same_transitions_on_both_executors(tmp_path: Path, ray_cluster) -> None:  # noqa: ANN001
    """A collection (random actions, seeded per episode) locally and on the two-node cluster: identical
    transitions, episode for episode (the driver records an ordered stream, so in the same order too)."""
    args = ["collect", "--controller", "pd", "--worlds", "own:7,21,30", "--episodes-per-world", "1",
            "--updates-per-episode", "0", "--policy", "random"]
    local, remote = f"sqlite:///{tmp_path / 'local.db'}", f"sqlite:///{tmp_path / 'ray.db'}"
    assert _cbfsac(local, *args, "--workers", "2").returncode == 0
    on_ray = _cbfsac(remote, *args, "--executor", "ray", "--ray-address", ray_cluster.address, env=ray_cluster.env)
    assert on_ray.returncode == 0, on_ray.stderr[-2000:]
    stored = []
    for url in (local, remote):
        with make_engine(url).connect() as conn:
            stored.append(conn.execute(select(Episode.world_id, Transition.step, *[Transition.__table__.c[c] for c in (
                "theta", "v", "alpha", "h", "alpha_dot", "reward", "done", "truncated")]).join(
                Episode, Episode.id == Transition.episode_id).order_by(Transition.id)).all())
    assert len(stored[0]) > 60 and stored[0] == stored[1]


def test_an_eval_on_the_cluster_into_postgresql_equals_the_local_run(pg_url: str, ray_cluster) -> None:  # noqa: ANN001
    args = ["eval", "--controller", "pd", "--worlds", "own:2,14,21,33", "--json"]
    local = _cbfsac(pg_url, *args, "--workers", "2")
    remote = _cbfsac(pg_url, *args, "--executor", "ray", "--ray-address", ray_cluster.address, env=ray_cluster.env)
    assert local.returncode == 0 and remote.returncode == 0, remote.stderr[-2000:]
    runs = [json.loads(out.stdout.strip().splitlines()[-1])["eval_run_id"] for out in (local, remote)]
    a, b = (_episodes(pg_url, run) for run in runs)
    assert len(a) == len(b) == 4
    assert a[SAME].equals(b[SAME])
    for ea, eb in zip(a["id"], b["id"], strict=True):  # recorded by the Ray workers, trace and all
        ta, tb = load_trace(make_engine(pg_url), int(ea)), load_trace(make_engine(pg_url), int(eb))
        assert ta.keys() == tb.keys()
        assert all(np.array_equal(ta[k], tb[k]) for k in ta if k != "solve_ms"), "a trace differs"  # solve_ms: a clock


def test_ctrl_c_cancels_the_episodes_in_flight_and_resume_finishes_the_run(pg_url: str, ray_cluster) -> None:  # noqa: ANN001
    args = [sys.executable, "-m", "cbfsac_cli", "--db", pg_url, *SHORT, "eval", "--controller", "pd", "--worlds",
            "own:0-9", "--trials", "2", "--executor", "ray", "--ray-address", ray_cluster.address]
    command = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               env=ray_cluster.env, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    engine = make_engine(pg_url)
    stored = functools.partial(_stored, engine)

    deadline = time.monotonic() + 240
    while stored() < 3 and time.monotonic() < deadline and command.poll() is None:
        time.sleep(0.3)
    command.send_signal(signal.SIGINT)
    out, err = command.communicate(timeout=120)
    assert command.returncode == 130, err[-2000:]
    assert "Traceback" not in err, err[-3000:]
    assert "rerun the same command with --resume" in " ".join(out.split())  # rich wraps at 80 columns
    kept = stored()
    assert 3 <= kept < 20
    time.sleep(3.0)
    assert stored() == kept  # the cancelled episodes did not go on writing after the command ended
    with engine.connect() as conn:
        assert conn.execute(select(Run.status)).scalar_one() == "interrupted"
    resumed = _cbfsac(pg_url, *args[5:], "--resume", "--json", env=ray_cluster.env)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert f"{kept} of 20 episodes already done" in resumed.stderr
    frame = episodes_frame(engine)
    assert len(frame) == 20 and not frame.duplicated(["world_id", "trial"]).any()


def test_a_sweep_on_a_private_ray_instance(tmp_path: Path) -> None:
    """No --ray-address and no RAY_ADDRESS: a Ray instance of this machine's own, for the command only."""
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    done = _cbfsac(f"sqlite:///{tmp_path / 's.db'}", "sweep", "--controller", "pd", "--alphas", "0.5,2",
                   "--worlds", "own:3", "--executor", "ray", "--workers", "2", "--json", env=env)
    assert done.returncode == 0, done.stderr[-2000:]
    assert [r["episodes"] for r in json.loads(done.stdout.strip().splitlines()[-1])["runs"]] == [1, 1]


# -------------------------------------------------------------------------------- a cluster that is not there
runner = CliRunner()


@pytest.mark.parametrize("how", ["option", "env"])
def test_a_ray_address_nothing_answers_on_is_one_line(tmp_path: Path, how: str) -> None:
    address = f"127.0.0.1:{free_port()}"
    option = ["--ray-address", address] if how == "option" else []
    env = {"RAY_ADDRESS": address} if how == "env" else {}
    result = runner.invoke(app, ["--db", f"sqlite:///{tmp_path / 's.db'}", "eval", "--worlds", "own:0",
                                 "--executor", "ray", *option], env=env)
    assert result.exit_code == 3, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and f"cannot reach the Ray cluster at {address}: Connection refused" in lines[0]
    assert "ray start --head" in lines[0]
    assert not (tmp_path / "s.db").exists() or not episodes_frame(make_engine(f"sqlite:///{tmp_path / 's.db'}")).size


@pytest.mark.parametrize("address", ["nohost", "ray://10.0.0.5:10001", "127.0.0.1:99999"])
def test_a_malformed_ray_address_is_a_usage_error(address: str) -> None:
    result = runner.invoke(app, ["eval", "--worlds", "own:0", "--executor", "ray", "--ray-address", address])
    assert result.exit_code == 2 and len(result.stderr.strip().splitlines()) == 1, result.output


def test_ray_address_needs_the_ray_executor() -> None:
    result = runner.invoke(app, ["eval", "--worlds", "own:0", "--ray-address", "127.0.0.1:6379"])
    assert result.exit_code == 2 and "--ray-address goes with --executor ray" in result.stderr


def test_a_ray_worker_killed_mid_episode_is_retried_and_the_eval_completes_once(pg_url: str, ray_cluster) -> None:  # noqa: ANN001
    args = [sys.executable, "-m", "cbfsac_cli", "--db", pg_url, *SHORT, "eval", "--controller", "pd", "--worlds",
            "own:0-5", "--trials", "2", "--executor", "ray", "--ray-address", ray_cluster.address, "--json"]
    command = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ray_cluster.env)
    engine = make_engine(pg_url)
    stored = functools.partial(_stored, engine)

    def running_episodes() -> list[int]:  # Ray names a worker's process after the task it runs
        found = []
        for entry in Path("/proc").iterdir():
            if entry.name.isdigit():
                try:
                    if (entry / "cmdline").read_bytes().startswith(b"ray::run_episode"):
                        found.append(int(entry.name))
                except OSError:
                    continue
        return found

    deadline, killed = time.monotonic() + 240, None
    while killed is None and time.monotonic() < deadline and command.poll() is None:
        workers = running_episodes() if stored() >= 1 else []
        if workers:
            killed = workers[0]
            os.kill(killed, signal.SIGKILL)
        time.sleep(0.1)
    out, err = command.communicate(timeout=300)
    assert killed is not None, "no Ray worker was seen running an episode"
    assert command.returncode == 0, err[-2000:]
    frame = episodes_frame(engine)
    assert len(frame) == 12 and not frame.duplicated(["world_id", "trial"]).any()
