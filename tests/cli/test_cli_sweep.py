"""`cbfsac sweep` end to end on one world with short episodes: an eval run per alpha on the same seeds, marked
as a sweep, --resume adds none, --steps spans the config's bounds, and one-line input errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cbfsac_cli.cli.main import app
from cbfsac_cli.store import episodes_frame, list_runs, make_engine

runner = CliRunner()


def _db(tmp_path: Path) -> list[str]:
    return ["--db", f"sqlite:///{tmp_path / 'sweep.db'}", "--set", "episode.timeout_s=3.0"]


def _last_json(output: str) -> dict:
    return json.loads(output.strip().splitlines()[-1])


def test_sweep_runs_one_eval_run_per_alpha_and_resume_adds_none(tmp_path: Path) -> None:
    args = [*_db(tmp_path), "sweep", "--controller", "pd", "--alphas", "4,2", "--worlds", "7", "--trials", "1"]
    first = runner.invoke(app, [*args, "--json"])
    assert first.exit_code == 0, first.output
    summary = _last_json(first.stdout)
    assert summary["controller"] == "pd"
    assert [r["alpha"] for r in summary["runs"]] == [2.0, 4.0]  # sorted
    assert all(r["episodes"] == 1 for r in summary["runs"])
    for r in summary["runs"]:
        assert r["success_rate"] + r["collision_rate"] + r["timeout_rate"] == pytest.approx(1.0)
        assert r["infeasible_per_episode"] is not None
    engine = make_engine(f"sqlite:///{tmp_path / 'sweep.db'}")
    runs = list_runs(engine, kind="eval")
    assert [r.id for r in runs] == [r["eval_run_id"] for r in summary["runs"]]
    for run, alpha in zip(runs, (2.0, 4.0), strict=True):
        notes = json.loads(run.notes)
        assert notes["sweep"] == {"controller": "pd", "alphas": [2.0, 4.0]}
        assert run.alpha == repr(alpha)  # the run's alpha column (migration 0004)
        assert notes["signature"]["rows"][0]["alpha"] == alpha
    frame = episodes_frame(engine)
    assert len(frame) == 2 and set(frame["cbf_mode"]) == {"const"}
    assert frame["seed"].nunique() == 1  # the same (world, trial) seed at every alpha
    assert [e["alpha"] for e in frame["extra"]] == [2.0, 4.0]

    again = runner.invoke(app, args)
    assert again.exit_code == 0, again.output
    assert len(episodes_frame(engine)) == 4 and len(list_runs(engine, kind="eval")) == 4  # without --resume: anew
    resumed = runner.invoke(app, [*args, "--resume"])
    assert resumed.exit_code == 0, resumed.output
    assert len(episodes_frame(engine)) == 4 and len(list_runs(engine, kind="eval")) == 4  # nothing new
    assert "resuming eval runs 3 (PD alpha=2: 1 of 1), 4 (PD alpha=4: 1 of 1)" in resumed.output
    assert "PD alpha sweep" in resumed.output and "PD alpha=2" in resumed.output


def test_steps_span_alpha_min_to_alpha_max_of_the_resolved_config(tmp_path: Path) -> None:
    bounds = ["--set", "zcbf.pd.alpha_min=2.0", "--set", "zcbf.pd.alpha_max=8.0"]
    args = [*_db(tmp_path), *bounds, "sweep", "--controller", "pd", "--steps", "3",
            "--worlds", "7", "--json"]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    assert [r["alpha"] for r in _last_json(result.stdout)["runs"]] == [2.0, 4.0, 8.0]


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--alphas", "0.1,abc"], "'abc' is not a number"),
        (["--alphas", "0.1,-0.2"], "every alpha must be a finite number > 0"),
        (["--alphas", "0,0.1"], "every alpha must be a finite number > 0"),
        (["--alphas", "nan"], "every alpha must be a finite number > 0"),
        (["--alphas", "0.1,,0.2"], "empty entry"),
        (["--alphas", "0.1", "--steps", "3"], "give exactly one of --alphas"),
        ([], "give exactly one of --alphas"),
        (["--steps", "1"], "--steps must be >= 2"),
        (["--controller", "dwa", "--steps", "3"], "--controller dwa has no ZCBF"),
        (["--controller", "lqr", "--steps", "3"], "--controller lqr is not a controller"),
        (["--steps", "3", "--workers", "0"], "Invalid value for '--workers'"),
        (["--steps", "3", "--worlds", "own:4000"], "unknown world id(s) 4000"),
    ],
)
def test_sweep_bad_input_is_one_line_exit_2(tmp_path: Path, extra: list[str], message: str) -> None:
    result = runner.invoke(app, [*_db(tmp_path), "sweep", "--worlds", "7", *extra])
    assert result.exit_code == 2, result.output
    assert message in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and "Traceback" not in result.output
    db = tmp_path / "sweep.db"
    assert not db.exists() or not list_runs(make_engine(f"sqlite:///{db}"), kind="eval")  # nothing ran
