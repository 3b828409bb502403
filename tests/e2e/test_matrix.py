"""`cbfsac eval --matrix`: every Table-I row on the same worlds and seeds; --resume adds nothing."""

from __future__ import annotations

import json
from pathlib import Path

from typer.testing import CliRunner

from cbfsac_cli.cli.main import app
from cbfsac_cli.config import load_config
from cbfsac_cli.runtime.learning import learner
from cbfsac_cli.store import episodes_frame, make_engine, upgrade

runner = CliRunner()
FAST = ["--set", "episode.timeout_s=8.0", "--set", "sac.hidden=[16, 16]"]


def test_matrix_runs_every_row_and_resume_adds_nothing(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'matrix.db'}"
    engine = make_engine(url)
    upgrade(engine)
    cfg = load_config(overrides=FAST[1::2])
    for ctrl in ("mpc", "pd"):  # untrained policies are enough to exercise the SAC rows
        learner.save_agent(engine, learner.new_agent(cfg, ctrl, seed=0), None, 0, ctrl, {}, None)
    args = ["--db", url, *FAST, "eval", "--matrix", "--worlds", "own:21", "--trials", "1", "--json"]
    first = runner.invoke(app, args)
    assert first.exit_code == 0, first.output
    summary = json.loads(first.stdout.strip().splitlines()[-1])
    rows = {r["row"] for r in summary["rows"]}
    assert rows == {"MPC no ZCBF", "MPC const alpha", "MPC schedule", "MPC SAC", "MPC SAC (spot)", "PD no ZCBF",
                    "PD const alpha", "PD schedule", "PD SAC", "DWA"}
    frame = episodes_frame(engine, [summary["eval_run_id"]])
    assert len(frame) == 10 and frame["seed"].nunique() == 1  # the same world and trial: the same seed in every row
    again = runner.invoke(app, [*args, "--resume"])
    assert again.exit_code == 0, again.output
    assert len(episodes_frame(engine)) == 10


def test_matrix_refuses_row_options(tmp_path: Path) -> None:
    result = runner.invoke(app, ["--db", f"sqlite:///{tmp_path / 'm.db'}", "eval", "--matrix", "--cbf", "none"])
    assert result.exit_code == 2 and "--matrix runs every row itself" in result.stderr
