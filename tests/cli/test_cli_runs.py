"""`cbfsac runs` (list, show, end) and read-only inspection, through Typer's CliRunner on real SQLite stores: a
dead learner of another host no longer blocks training, and a store this user cannot write can still be read."""

from __future__ import annotations

import json
import os
import socket
from pathlib import Path

import pytest
from sqlalchemy import Engine, text
from typer.testing import CliRunner

from cbfsac_cli.cli.main import app
from cbfsac_cli.errors import UsageError
from cbfsac_cli.store import make_engine, record_episode, start_run, upgrade
from cbfsac_cli.store.policies import save_policy
from cbfsac_cli.store.runs import find_run, start_learner_run

runner = CliRunner()
#: A process id no process has (pid_max is at most 2^22 on Linux).
DEAD_PID = 2**22 + 7


def _store(tmp_path: Path) -> tuple[Engine, str]:
    url = f"sqlite:///{tmp_path / 'store.db'}"
    engine = make_engine(url)
    upgrade(engine)
    return engine, url


def _read_only(tmp_path: Path) -> str:
    """The same file opened read-only (SQLite's mode=ro): every write is refused, as for a user without rights."""
    return f"sqlite:///file:{tmp_path / 'store.db'}?mode=ro&uri=true"


def _owned_by(engine: Engine, run_id: int, host: str, pid: int) -> None:
    with engine.begin() as conn:
        conn.execute(text("UPDATE runs SET owner_host = :h, owner_pid = :p WHERE id = :i"),
                     {"h": host, "p": pid, "i": run_id})


def _episode(engine: Engine, run_id: int, world: int) -> None:
    record_episode(engine, run_id, {"world_set": "own", "world_id": world, "controller": "pd", "cbf_mode": "const",
                                    "outcome": "success", "robot": "jackal", "seed": world, "trial": 0,
                                    "sim_time": 10.0, "barn_score": 0.3, "wall_time": 1.0, "steps": 10,
                                    "extra": {"alpha": 1.5}})


def test_runs_lists_each_run_with_its_episodes_and_versions(tmp_path: Path) -> None:
    engine, url = _store(tmp_path)
    evaluation = start_run(engine, "eval", "cbfsac eval --controller pd", {}, "0.1.0", alpha="1.5")
    for world in range(3):
        _episode(engine, evaluation, world)
    learner = start_learner_run(engine, "train", "cbfsac train --controller pd", {}, "0.1.0", "pd")
    save_policy(engine, b"weights", None, 10, "pd", None, run_id=learner)
    result = runner.invoke(app, ["--db", url, "runs", "--json"])
    assert result.exit_code == 0, result.output
    rows = {r["id"]: r for r in json.loads(result.output)}
    assert rows[evaluation]["episodes"] == 3 and rows[evaluation]["versions"] == 0
    assert rows[evaluation]["alpha"] == "1.5" and rows[evaluation]["status"] == "running"
    assert rows[learner]["versions"] == 1 and rows[learner]["kind"] == "train"
    assert rows[learner]["owner_host"] == socket.gethostname() and rows[learner]["owner_pid"] == os.getpid()
    table = runner.invoke(app, ["--db", url, "runs"])
    assert table.exit_code == 0 and "2 runs" in table.output and "cbfsac" in table.output
    assert all(len(line) <= 80 for line in table.output.splitlines())
    only = runner.invoke(app, ["--db", url, "runs", "--status", "done", "--json"])
    assert json.loads(only.output) == []
    bad = runner.invoke(app, ["--db", url, "runs", "--status", "finished"])
    assert bad.exit_code == 2 and "--status 'finished'" in bad.stderr
    shown = runner.invoke(app, ["--db", url, "runs", "show", str(evaluation), "--json"])
    assert json.loads(shown.output)["command"] == "cbfsac eval --controller pd"
    missing = runner.invoke(app, ["--db", url, "runs", "show", "99"])
    assert missing.exit_code == 2 and "run 99 does not exist" in missing.stderr


def test_runs_end_frees_a_dead_learner_of_another_host(tmp_path: Path) -> None:
    engine, url = _store(tmp_path)
    learner = start_learner_run(engine, "train", "cbfsac train --controller mpc --watch", {}, "0.1.0", "mpc")
    _owned_by(engine, learner, "a-machine-that-died", 1234)
    with pytest.raises(UsageError, match="already the mpc learner"):
        start_learner_run(engine, "train", "cbfsac train --controller mpc", {}, "0.1.0", "mpc")
    asked = runner.invoke(app, ["--db", url, "runs", "end", str(learner), "--reason", "node lost"])
    assert asked.exit_code == 2 and "add --force" in asked.stderr and "a-machine-that-died" in asked.stderr
    assert find_run(engine, learner).status == "running"
    ended = runner.invoke(app, ["--db", url, "runs", "end", str(learner), "--reason", "node lost", "--force"])
    assert ended.exit_code == 0 and f"run {learner} (train) marked crashed: node lost" in ended.output
    run = find_run(engine, learner)
    assert run.status == "crashed" and run.ended_at is not None and "node lost" in json.loads(run.notes)["error"]
    start_learner_run(engine, "train", "cbfsac train --controller mpc", {}, "0.1.0", "mpc")  # no longer blocked
    again = runner.invoke(app, ["--db", url, "runs", "end", str(learner), "--reason", "twice"])
    assert again.exit_code == 2 and "is not running (it is crashed)" in again.stderr


def test_runs_end_refuses_a_run_alive_on_this_host(tmp_path: Path) -> None:
    engine, url = _store(tmp_path)
    alive = start_run(engine, "eval", "cbfsac eval", {}, "0.1.0")  # owned by this (live) test process
    result = runner.invoke(app, ["--db", url, "runs", "end", str(alive), "--reason", "x", "--force"])
    assert result.exit_code == 2 and "is alive here" in result.stderr
    assert find_run(engine, alive).status == "running"


def test_a_read_only_store_can_be_inspected_and_shows_dead_runs_as_probably_crashed(tmp_path: Path) -> None:
    engine, _ = _store(tmp_path)
    dead = start_run(engine, "eval", "cbfsac eval --controller pd --worlds own:0-1", {}, "0.1.0", alpha="1.5")
    for world in range(2):
        _episode(engine, dead, world)
    _owned_by(engine, dead, socket.gethostname(), DEAD_PID)  # its process gone, nothing ended it
    save_policy(engine, b"weights", None, 10, "pd", None, run_id=dead)
    engine.dispose()
    ro = _read_only(tmp_path)
    stats = runner.invoke(app, ["--db", ro, "db", "stats"])
    assert stats.exit_code == 0, stats.stderr
    assert "probably crashed" in stats.output
    policies = runner.invoke(app, ["--db", ro, "policy", "list", "--json"])
    assert policies.exit_code == 0 and json.loads(policies.output)[0]["run_status"] == "probably crashed"
    listed = runner.invoke(app, ["--db", ro, "runs", "--json"])
    assert listed.exit_code == 0 and json.loads(listed.output)[0]["status"] == "probably crashed"
    report = runner.invoke(app, ["--db", ro, "report", "--out", str(tmp_path / "report")])
    assert report.exit_code == 0, report.stderr
    assert find_run(make_engine(f"sqlite:///{tmp_path / 'store.db'}"), dead).status == "running"  # not written
    refused = runner.invoke(app, ["--db", ro, "runs", "end", str(dead), "--reason", "x"])
    assert refused.exit_code == 3 and "readonly" in refused.stderr


def test_a_postgresql_role_that_may_only_read_can_inspect_the_store(pg_url: str) -> None:
    import psycopg
    from sqlalchemy.engine import make_url

    engine = make_engine(pg_url)
    upgrade(engine)
    dead = start_run(engine, "eval", "cbfsac eval --controller pd", {}, "0.1.0", alpha="1.5")
    _episode(engine, dead, 0)
    _owned_by(engine, dead, socket.gethostname(), DEAD_PID)
    engine.dispose()
    url = make_url(pg_url)
    with psycopg.connect(host=url.host, port=url.port, user=url.username, password=url.password,
                         dbname=url.database, autocommit=True) as conn:
        role = f"r_{url.database}"[:60]  # roles are the cluster's: one per test database
        conn.execute(f"CREATE ROLE \"{role}\" LOGIN PASSWORD 'reader'")
        conn.execute(f'GRANT CONNECT ON DATABASE "{url.database}" TO "{role}"')
        conn.execute(f'GRANT USAGE ON SCHEMA public TO "{role}"')
        conn.execute(f'GRANT SELECT ON ALL TABLES IN SCHEMA public TO "{role}"')
    reader = url.set(username=role, password="reader").render_as_string(hide_password=False)
    for args in (["db", "stats"], ["policy", "list", "--json"], ["runs", "--json"]):
        result = runner.invoke(app, ["--db", reader, *args])
        assert result.exit_code == 0, (args, result.stderr)
    assert json.loads(runner.invoke(app, ["--db", reader, "runs", "--json"]).output)[0]["status"] == "probably crashed"
    assert find_run(make_engine(pg_url), dead).status == "running"  # nothing was written


def test_a_store_password_never_reaches_a_run_or_a_listing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from cbfsac_cli.cli.state import command_line

    typed = ["cbfsac", "--db", "postgresql://cbf:s3cr@t@db.lab/store", "eval", "--controller", "pd"]
    monkeypatch.setattr("sys.argv", typed)
    assert command_line() == "cbfsac --db postgresql://cbf:***@db.lab/store eval --controller pd"
    engine, url = _store(tmp_path)
    start_run(engine, "eval", " ".join(typed), {}, "0.1.0")  # as a run of an older cbfsac stored it
    for args in (["runs"], ["runs", "--json"], ["runs", "show", "1", "--json"]):
        result = runner.invoke(app, ["--db", url, *args])
        assert result.exit_code == 0 and "s3cr" not in result.output and "cbf:***@db.lab" in result.output
