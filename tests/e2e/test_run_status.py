"""Run status that tells the truth: SIGTERM ends a run like Ctrl-C, a failure is `failed` with its reason."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from sqlalchemy import func, select
from typer.testing import CliRunner

from cbfsac_cli.cli.main import app
from cbfsac_cli.store import find_run, make_engine
from cbfsac_cli.store.models import Episode

runner = CliRunner()


@pytest.mark.timeout(300)
def test_sigterm_marks_the_run_interrupted_and_keeps_its_episodes(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'term.db'}"
    assert runner.invoke(app, ["--db", url, "db", "upgrade"]).exit_code == 0
    proc = subprocess.Popen([sys.executable, "-m", "cbfsac_cli.cli.main", "--db", url, "eval", "--controller",
                             "mpc", "--cbf", "none", "--worlds", "own:0-19"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    engine = make_engine(url)
    deadline = time.monotonic() + 200
    stored = 0
    while stored < 1 and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.5)
        with engine.connect() as conn:
            stored = conn.execute(select(func.count()).select_from(Episode)).scalar_one()
    assert stored >= 1, "no episode was stored"
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    run = find_run(engine, kind="eval")
    assert run is not None and run.status == "interrupted" and run.ended_at is not None
    with engine.connect() as conn:
        assert conn.execute(select(func.count()).select_from(Episode)).scalar_one() >= stored
    assert "--resume" in out + err  # the way on is named


def test_a_failing_collect_is_failed_with_its_reason(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from cbfsac_cli.runtime.learning import collect

    def broken(*args: object, **kwargs: object) -> None:
        raise RuntimeError("the simulator went away\nsecond line never stored")

    monkeypatch.setattr(collect, "collect", broken)
    url = f"sqlite:///{tmp_path / 'fail.db'}"
    result = runner.invoke(app, ["--db", url, "collect", "--controller", "pd", "--worlds", "7",
                                 "--episodes-per-world", "1", "--policy", "random"])
    assert result.exit_code != 0
    run = find_run(make_engine(url), kind="collect")
    assert run is not None and run.status == "failed"
    assert json.loads(run.notes or "{}")["error"] == "RuntimeError: the simulator went away"


def _eval_process(url: str, *extra: str) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "cbfsac_cli.cli.main", "--db", url, "eval", "--controller", "mpc",
                             "--cbf", "none", "--worlds", "own:0-5", *extra], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})


def _wait_for_an_episode(url: str, proc: subprocess.Popen[str]) -> int:
    engine = make_engine(url)
    deadline, stored = time.monotonic() + 200, 0
    while stored < 1 and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.3)
        with engine.connect() as conn:
            stored = conn.execute(select(func.count()).select_from(Episode)).scalar_one()
    assert stored >= 1, "no episode was stored"
    return stored


@pytest.mark.timeout(300)
def test_a_killed_run_shows_as_crashed_and_a_resume_finishes_it_without_duplicates(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'crash.db'}"
    assert runner.invoke(app, ["--db", url, "db", "upgrade"]).exit_code == 0
    proc = _eval_process(url)
    _wait_for_an_episode(url, proc)
    proc.kill()  # kill -9: nothing in the process runs to end its run
    proc.communicate(timeout=30)
    engine = make_engine(url)
    assert find_run(engine, kind="eval").status == "running"  # what the store says until someone checks
    stats = runner.invoke(app, ["--db", url, "db", "stats"])
    assert stats.exit_code == 0 and "1 crashed" in stats.output, stats.output
    resumed = runner.invoke(app, ["--db", url, "eval", "--controller", "mpc", "--cbf", "none", "--worlds", "own:0-5",
                                  "--resume", "--json"])
    assert resumed.exit_code == 0, resumed.output
    run = find_run(engine, kind="eval")
    assert run.status == "done"
    with engine.connect() as conn:
        keys = conn.execute(select(Episode.world_id, Episode.trial).where(Episode.run_id == run.id)).all()
    assert len(keys) == len(set(keys)) == 6


@pytest.mark.timeout(300)
def test_a_second_resume_of_a_run_in_progress_is_refused(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'lease.db'}"
    assert runner.invoke(app, ["--db", url, "db", "upgrade"]).exit_code == 0
    first = _eval_process(url)
    try:
        _wait_for_an_episode(url, first)
        second = runner.invoke(app, ["--db", url, "eval", "--controller", "mpc", "--cbf", "none", "--worlds",
                                     "own:0-5", "--resume"])
        assert second.exit_code == 2, second.output
        assert "is in progress (pid" in second.output
    finally:
        first.send_signal(signal.SIGTERM)
        first.communicate(timeout=60)


def test_the_migration_keeps_one_copy_of_an_episode_stored_twice(tmp_path: Path) -> None:
    from sqlalchemy import text

    from cbfsac_cli.store import upgrade

    engine = make_engine(f"sqlite:///{tmp_path / 'dup.db'}")
    upgrade(engine, "0001")
    with engine.begin() as conn:
        conn.execute(text("INSERT INTO runs (id, kind, command, config, version, started_at, status) VALUES "
                          "(1, 'eval', 'c', '{}', 'v', '2026-12-17', 'done')"))
        for episode_id in (1, 2, 3):  # 1 and 2: the same job stored twice; 3: another trial
            conn.execute(text("INSERT INTO episodes (id, run_id, world_set, world_id, controller, cbf_mode, robot, "
                              "trial, outcome, n_transitions, created_at) VALUES (:i, 1, 'own', 7, 'mpc', 'none', "
                              "'jackal', :t, 'success', 0, '2026-12-17')"), {"i": episode_id,
                                                                              "t": 0 if episode_id < 3 else 1})
    upgrade(engine)
    with engine.connect() as conn:
        assert [i for (i,) in conn.execute(text("SELECT id FROM episodes ORDER BY id"))] == [1, 3]


def test_a_running_run_from_before_owners_were_recorded_is_crashed_not_a_lease_forever(tmp_path: Path) -> None:
    from sqlalchemy import text

    from cbfsac_cli.store import claim_run, reap_crashed, start_run

    engine = make_engine(f"sqlite:///{tmp_path / 'old.db'}")
    runner.invoke(app, ["--db", str(engine.url), "db", "upgrade"])
    run_id = start_run(engine, "eval", "c", {}, "v")
    with engine.begin() as conn:  # what a store migrated from 0001 holds for a run that never ended
        conn.execute(text("UPDATE runs SET owner_host = NULL, owner_pid = NULL WHERE id = :i"), {"i": run_id})
    assert reap_crashed(engine) == [run_id]
    claim_run(engine, run_id)  # resumable
    assert find_run(engine, run_id).status == "running"


def _children(pid: int) -> list[str]:
    """Command lines of the processes whose parent is `pid` (Linux /proc)."""
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
                if int(fields[1]) == pid:
                    out.append((entry / "cmdline").read_bytes().replace(b"\0", b" ").decode())
            except (OSError, IndexError, ValueError):
                continue
    return out


@pytest.mark.timeout(300)
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc; fork server start-up is Linux's")
@pytest.mark.parametrize("delay_s", [0.0, 0.3, 1.5, 3.0])
def test_ctrl_c_while_the_workers_start_is_one_line(tmp_path: Path, delay_s: float) -> None:
    """Ctrl-C reaches the whole process group (the command, the workers' fork server, the workers): at any
    moment of start-up it ends in one line and exit 130 (it printed ~80 lines of KeyboardInterrupt tracebacks,
    from the CLI's imports and the fork server's own start-up and torch import). The delays count from the
    moment the fork server process exists (the command is past its interpreter's start by then)."""
    url = f"sqlite:///{tmp_path / 'int.db'}"
    proc = subprocess.Popen([sys.executable, "-m", "cbfsac_cli", "--db", url, "eval", "--controller", "pd",
                             "--worlds", "own:0-3", "--workers", "2"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 60
    while not any("forkserver" in c for c in _children(proc.pid)) and time.monotonic() < deadline:
        time.sleep(0.005)
    time.sleep(delay_s)
    os.killpg(proc.pid, signal.SIGINT)  # as a terminal's Ctrl-C does
    out, err = proc.communicate(timeout=120)
    # 130, or ended by the SIGINT's default action in a narrow window (seen at ~0.3 s; a shell shows 130 for both)
    assert proc.returncode in (130, -signal.SIGINT), err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    assert len(err.strip().splitlines()) <= 2, err
