"""The report's alpha sweep on a small synthetic store: the figure, its CSV and section from the runs
`cbfsac sweep` marks, the SAC / schedule rows beside it, sweep runs kept out of Table I, and the hint when
there is no sweep."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest
from sqlalchemy import Engine
from typer.testing import CliRunner

from cbfsac_cli.cli.main import app
from cbfsac_cli.cli.sweep_cmd import sweep_note
from cbfsac_cli.report.build import build_report
from cbfsac_cli.report.gather import sweep_alphas
from cbfsac_cli.report.intervals import wilson_interval
from cbfsac_cli.store import episodes as episode_store
from cbfsac_cli.store import list_runs, make_engine, record_episode, start_run, upgrade

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
ALPHAS = [0.025, 0.1, 0.5]
#: Outcomes on worlds 0-3 per alpha: the small alpha deadlocks, the large one collides.
SWEEP_OUTCOMES = {
    0.025: ["success", "timeout", "timeout", "timeout"],
    0.1: ["success", "success", "success", "collision"],
    0.5: ["success", "collision", "collision", "collision"],
}


@pytest.fixture(autouse=True)
def _schedule_mode(monkeypatch: pytest.MonkeyPatch) -> None:
    """Accept cbf_mode "schedule" in the store whether or not store/episodes.py lists it yet."""
    modes = tuple(dict.fromkeys([*episode_store.CBF_MODES, "schedule"]))
    monkeypatch.setitem(episode_store._CHOICES, "cbf_mode", modes)


def _add(engine: Engine, run: int, mode: str, world: int, outcome: str, alpha: float | None = None,
         infeasible: int = 0) -> None:
    meta = {"world_set": "own", "world_id": world, "controller": "mpc", "cbf_mode": mode, "outcome": outcome,
            "robot": "jackal", "seed": world, "trial": 0, "sim_time": 20.0 + world, "path_length": 10.0,
            "min_clearance": 0.1, "barn_score": 0.25 if outcome == "success" else 0.0, "wall_time": 1.0,
            "steps": 30, "infeasible": infeasible, "extra": {"alpha": alpha}}
    record_episode(engine, run, meta)


def _store(path: Path, sweep: bool) -> Engine:
    path.mkdir(parents=True, exist_ok=True)
    engine = make_engine(f"sqlite:///{path / 'sweep.db'}")
    upgrade(engine)
    plain = start_run(engine, "eval", "cbfsac eval --controller mpc --cbf const", {}, "0.1.0",
                      notes=json.dumps({"signature": {"rows": []}}))
    for world in range(4):
        _add(engine, plain, "const", world, "success")
        _add(engine, plain, "sac", world, "success" if world < 3 else "collision")
        _add(engine, plain, "schedule", world, "success" if world < 2 else "timeout")
    if sweep:
        for alpha in ALPHAS:
            row = {"controller": "mpc", "cbf": "const", "robot": "jackal", "alpha": alpha, "policy_version": None}
            notes = {"signature": {"rows": [row], "worlds": [f"own:{w}" for w in range(4)], "trials": 1, "seed": 0,
                                   "sweep": True}, "sweep": sweep_note("mpc", ALPHAS)}
            run = start_run(engine, "eval", "cbfsac sweep --controller mpc", {}, "0.1.0", notes=json.dumps(notes),
                            alpha=repr(alpha))
            for world, outcome in enumerate(SWEEP_OUTCOMES[alpha]):
                _add(engine, run, "const", world, outcome, alpha=alpha, infeasible=2 * world)
    return engine


def test_sweep_runs_give_the_figure_csv_and_section(tmp_path: Path) -> None:
    engine = _store(tmp_path, sweep=True)
    assert sorted(sweep_alphas(list_runs(engine, kind="eval")).values()) == ALPHAS
    out = tmp_path / "out"
    result = build_report(engine, None, out, "all", trace_sample=5)
    assert result.figures["alpha_sweep"].read_bytes()[:8] == PNG_MAGIC
    assert result.figures["frontier"].read_bytes()[:8] == PNG_MAGIC  # time to goal against failures, BARN vs alpha
    csv = pd.read_csv(result.csvs["alpha_sweep"])
    assert list(csv["alpha"]) == ALPHAS and list(csv["episodes"]) == [4, 4, 4]
    assert list(csv["success_rate"]) == [0.25, 0.75, 0.25]
    assert list(csv["timeout_rate"]) == [0.75, 0.0, 0.0] and list(csv["collision_rate"]) == [0.0, 0.25, 0.75]
    assert (csv.loc[1, "ci_low"], csv.loc[1, "ci_high"]) == pytest.approx(wilson_interval(3, 4))
    assert (csv.loc[2, "collision_ci_low"], csv.loc[2, "collision_ci_high"]) == pytest.approx(wilson_interval(3, 4))
    assert list(csv["infeasible_per_episode"]) == [3.0, 3.0, 3.0]  # (0 + 2 + 4 + 6) / 4
    # Table I keeps only the plain eval run: the sweep's alphas are not pooled into the const row.
    table = result.table1.set_index("label")
    assert table.loc["MPC const alpha", "episodes"] == 4 and table.loc["MPC const alpha", "success_rate"] == 1.0
    assert table.loc["MPC schedule", "episodes"] == 4
    md = result.markdown.read_text(encoding="utf-8")
    assert "## Alpha sweep: collisions versus deadlock" in md and "figures/alpha_sweep.png" in md
    assert "figures/frontier.png" in md and "95 % intervals over worlds" in md
    assert "MPC schedule (success 0.50), MPC SAC (success 0.75)" in md
    assert "| MPC | SAC (adaptive) | 4 |" in md and "| MPC | 0.1 | 4 | 1 |" not in md
    assert "alpha sweep figure missing" not in " ".join(result.notes)
    assert "Alpha sweep" in result.html.read_text(encoding="utf-8")


def test_without_sweep_the_report_names_the_command(tmp_path: Path) -> None:
    engine = _store(tmp_path, sweep=False)
    out = tmp_path / "out"
    hint = "cbfsac sweep --controller mpc --steps 5 --worlds test --trials 5"
    result = build_report(engine, None, out, "md", trace_sample=5)
    assert "alpha_sweep" not in result.figures and result.sweep.empty
    assert f"alpha sweep figure missing: no sweep runs in the selected eval runs; run {hint}" in result.notes
    assert pd.read_csv(result.csvs["alpha_sweep"]).empty
    assert hint in result.markdown.read_text(encoding="utf-8")
    cli = CliRunner().invoke(app, ["--db", str(engine.url), "report", "--out", str(tmp_path / "cli")])
    assert cli.exit_code == 0, cli.output
    # the hint carries the --db given, so it works as printed (rich wraps long notes)
    assert f"cbfsac--db{engine.url}sweep--controllermpc" in "".join(cli.output.split())


def test_table_one_sets_each_row_against_its_controllers_best_constant(tmp_path: Path) -> None:
    engine = _store(tmp_path, sweep=True)
    result = build_report(engine, None, tmp_path / "out", "md", trace_sample=5)
    table = result.table1.set_index("label")
    # BARN scores: the const row 0.25 (4 of 4), the sweep's best alpha 0.1 only 0.1875: the const row is the best.
    assert set(table["best_const"]) == {"const row"}
    assert table.loc["MPC SAC", "barn_vs_best"] == pytest.approx(-0.0625)  # 3 of 4 against 4 of 4, 0.25 each
    assert table.loc["MPC SAC", "success_vs_best"] == pytest.approx(-0.25)
    assert table.loc["MPC schedule", "barn_vs_best"] == pytest.approx(-0.125)
    assert table.loc["MPC SAC", "best_const_pairs"] == 4
    low, high = table.loc["MPC SAC", ["barn_vs_best_low", "barn_vs_best_high"]]
    assert low <= -0.0625 <= high
    md = result.markdown.read_text(encoding="utf-8")
    assert "-0.062 [" in md and "vs const row" in md and "the best constant" in md
    cli = CliRunner().invoke(app, ["--db", str(engine.url), "report", "--out", str(tmp_path / "cli")])
    assert cli.exit_code == 0 and "Against the best constant alpha" in cli.output


def test_a_report_into_the_same_folder_leaves_none_of_the_last_ones_files(tmp_path: Path) -> None:
    engine = _store(tmp_path, sweep=True)
    out = tmp_path / "out"
    build_report(engine, None, out, "all", trace_sample=5)
    (out / "figures" / "left_over.png").write_bytes(PNG_MAGIC)
    (out / "mine.txt").write_text("not the report's")
    result = build_report(engine, None, out, "md", trace_sample=5)
    assert not (out / "report.html").exists() and not (out / "figures" / "left_over.png").exists()
    assert result.markdown is not None and result.markdown.exists() and (out / "mine.txt").exists()
    assert {p.name for p in (out / "figures").glob("*.png")} == {p.name for p in result.figures.values()}
