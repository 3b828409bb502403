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
    from cbfsac_cli.runtime import collect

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
