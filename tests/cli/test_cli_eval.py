"""`cbfsac eval` end to end on two worlds: episodes written, --resume adds none, --json keys, input errors."""

from __future__ import annotations

import json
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
        (["--workers", "0"], "--workers must be >= 1"),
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
