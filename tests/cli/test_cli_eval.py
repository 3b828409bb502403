"""`cbfsac eval` end to end on two worlds: episodes written, --resume adds none, --json keys, input errors."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
from sqlalchemy import func, select
from typer.testing import CliRunner

from cbfsac_cli.cli.main import app
from cbfsac_cli.store import make_engine
from cbfsac_cli.store.models import Episode

runner = CliRunner()


def _db(tmp_path: Path) -> list[str]:
    return ["--db", f"sqlite:///{tmp_path / 'eval.db'}", "--set", "episode.timeout_s=20.0"]


def _episodes(tmp_path: Path) -> int:
    engine = make_engine(f"sqlite:///{tmp_path / 'eval.db'}")
    with engine.connect() as conn:
        return int(conn.execute(select(func.count()).select_from(Episode)).scalar_one())


def test_eval_writes_trials_x_worlds_and_resume_adds_none(tmp_path: Path) -> None:
    args = [*_db(tmp_path), "eval", "--controller", "pd", "--cbf", "none", "--worlds", "7,21", "--trials", "2",
            "--json"]
    first = runner.invoke(app, args)
    assert first.exit_code == 0, first.output
    summary = json.loads(first.stdout.strip().splitlines()[-1])
    assert summary["episodes"] == 4 and _episodes(tmp_path) == 4
    for key in ("eval_run_id", "success_rate", "collision_rate", "timeout_rate", "mean_barn_score"):
        assert key in summary
    rates = summary["success_rate"] + summary["collision_rate"] + summary["timeout_rate"]
    assert rates == pytest.approx(1.0)
    again = runner.invoke(app, [*args, "--resume"])
    assert again.exit_code == 0, again.output
    assert json.loads(again.stdout.strip().splitlines()[-1])["eval_run_id"] == summary["eval_run_id"]
    assert _episodes(tmp_path) == 4


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--worlds", "own:4000"], "unknown world id(s) 4000"),
        (["--workers", "0"], "Invalid value for '--workers'"),
        (["--controller", "lqr"], "lqr"),
        (["--cbf", "maybe"], "maybe"),
        (["--cbf", "none", "--alpha", "2"], "--alpha goes with --cbf const"),
        (["--cbf", "sac"], "holds no mpc policy yet"),
    ],
)
def test_eval_bad_input_exit_2(tmp_path: Path, extra: list[str], message: str) -> None:
    result = runner.invoke(app, [*_db(tmp_path), "eval", "--worlds", "7", *extra])
    assert result.exit_code == 2, result.output
    assert message in result.stderr
    assert "Traceback" not in result.output


@pytest.mark.parametrize("alpha", ["0", "-1", "nan"])
def test_eval_refuses_an_alpha_that_is_not_a_positive_slope_before_any_run(tmp_path: Path, alpha: str) -> None:
    """It was a ValueError traceback from inside the episode (three with --workers 2) and a failed run left in
    the store; now one line, and the store gains no run."""
    result = runner.invoke(app, [*_db(tmp_path), "eval", "--worlds", "7", "--alpha", alpha, "--workers", "2"])
    assert result.exit_code == 2, result.output
    assert "--alpha must be a finite number > 0" in result.stderr and "Traceback" not in result.output
    assert not (tmp_path / "eval.db").exists() or _episodes(tmp_path) == 0


def test_eval_trials_and_workers_below_one_answer_alike(tmp_path: Path) -> None:
    trials = runner.invoke(app, [*_db(tmp_path), "eval", "--worlds", "7", "--trials", "0"])
    workers = runner.invoke(app, [*_db(tmp_path), "eval", "--worlds", "7", "--workers", "0"])
    assert trials.exit_code == workers.exit_code == 2
    assert "Invalid value for '--trials'" in trials.stderr and "Invalid value for '--workers'" in workers.stderr
    assert len(trials.stderr.strip().splitlines()) == len(workers.stderr.strip().splitlines()) == 1
    assert trials.stderr.startswith("error: ") and workers.stderr.startswith("error: ")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="X displays are a Linux matter here")
def test_eval_gui_without_a_display_fails_at_once_with_the_reason(tmp_path: Path,
                                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    """PyBullet printed "cannot connect to X server" and hung forever."""
    monkeypatch.delenv("DISPLAY", raising=False)
    result = runner.invoke(app, [*_db(tmp_path), "eval", "--worlds", "7", "--gui"])
    assert result.exit_code == 2, result.output
    assert "DISPLAY is not set" in result.stderr
