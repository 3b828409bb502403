"""A server blip does not end a long command: a real PostgreSQL server restarted (`pg_ctl restart -m fast`)
under a running eval and a running collect; both finish, every episode stored exactly once. And the retry
itself: transient failures are retried, others and a spent window are not."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from sqlalchemy import func, select
from sqlalchemy.exc import IntegrityError, OperationalError

from cbfsac_cli.store import make_engine
from cbfsac_cli.store.engine import RETRY_ENV, retrying, transient
from cbfsac_cli.store.models import Episode, Run, Transition

ROOT = Path(__file__).resolve().parents[2]


def _lost() -> OperationalError:
    return OperationalError("SELECT 1", {}, Exception("server closed the connection unexpectedly"))


def test_transient_failures_are_retried_until_the_call_succeeds() -> None:
    calls = []

    @retrying
    def flaky() -> str:
        calls.append(1)
        if len(calls) < 3:
            raise _lost()
        return "written"

    assert flaky() == "written" and len(calls) == 3
    assert transient(_lost()) and not transient(IntegrityError("INSERT", {}, Exception("duplicate key")))


def test_other_failures_and_a_spent_window_raise_at_once(monkeypatch: pytest.MonkeyPatch) -> None:
    calls = []

    @retrying
    def broken() -> None:
        calls.append(1)
        raise IntegrityError("INSERT", {}, Exception("duplicate key"))

    with pytest.raises(IntegrityError):
        broken()
    assert len(calls) == 1
    monkeypatch.setenv(RETRY_ENV, "0")  # no window: the first loss is the error, as before

    @retrying
    def gone() -> None:
        calls.append(1)
        raise _lost()

    with pytest.raises(OperationalError):
        gone()
    assert len(calls) == 2


def _restart_under(args: list[str], pg_url: str, postgres_cluster, expect: int) -> None:  # noqa: ANN001
    """Run `cbfsac --db pg_url ARGS` and, once its first episode is stored, stop the server for 3 s (episodes end
    meanwhile and find no server) and start it again; the command must finish."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    command = subprocess.Popen([sys.executable, "-m", "cbfsac_cli", "--db", pg_url, *args], cwd=ROOT, env=env,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    engine = make_engine(pg_url)
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline and command.poll() is None:
            try:
                with engine.connect() as conn:
                    if conn.execute(select(func.count()).select_from(Episode)).scalar_one() >= 1:
                        break
            except Exception:  # noqa: BLE001 - the store is being created
                pass
            time.sleep(0.2)
        assert command.poll() is None, "the command ended before the restart"
        engine.dispose()
        assert postgres_cluster.restart(down_s=3.0) < 40
        _, err = command.communicate(timeout=300)
        assert command.returncode == 0, err[-2000:]
    finally:
        if command.poll() is None:
            command.kill()
    with engine.connect() as conn:
        keys = conn.execute(select(Episode.world_id, Episode.trial, Episode.run_id)).all()
        assert len(keys) == expect and len(set(keys)) == expect  # every episode, once
        assert {s for (s,) in conn.execute(select(Run.status))} == {"done"}
        steps = conn.execute(select(Transition.episode_id, func.count(), func.count(Transition.step.distinct()))
                             .group_by(Transition.episode_id)).all()
        assert all(n == distinct for _, n, distinct in steps)  # no tuple written twice


def test_an_eval_survives_a_server_restart(pg_url: str, postgres_cluster) -> None:  # noqa: ANN001
    _restart_under(["eval", "--controller", "pd", "--worlds", "own:0-5"], pg_url, postgres_cluster, 6)


def test_a_collect_survives_a_server_restart(pg_url: str, postgres_cluster) -> None:  # noqa: ANN001
    _restart_under(["collect", "--controller", "pd", "--worlds", "own:0-5", "--episodes-per-world", "1",
                    "--updates-per-episode", "0", "--policy", "random"], pg_url, postgres_cluster, 6)
