"""What a piped run or a log shows at 80 columns: the eval and sweep summaries keep every value whole; and
`cbfsac config show` gives each value's unit and source as configs/default.toml's comments carry them."""

from __future__ import annotations

import io

import pandas as pd
import pytest
from rich.console import Console
from typer.testing import CliRunner

from cbfsac_cli.cli.config_cmd import Annotation, parse_annotations, parse_comment
from cbfsac_cli.cli.eval_cmd import report_summary
from cbfsac_cli.cli.main import app
from cbfsac_cli.cli.sweep_cmd import print_summary
from cbfsac_cli.runtime.execution.evaluate import EvalRow

WIDTH = 80


def _console() -> tuple[Console, io.StringIO]:
    out = io.StringIO()
    return Console(file=out, width=WIDTH, color_system=None, force_terminal=False), out


def _lines(text: str) -> list[str]:
    lines = text.splitlines()
    assert all(len(line) <= WIDTH for line in lines), max(lines, key=len)
    assert "…" not in text  # rich's ellipsis: a value cut short
    return lines


def test_eval_summary_keeps_every_value_at_80_columns() -> None:
    # The widest realistic rows: long labels, a four-digit episode count, slow episodes.
    rows = [EvalRow("mpc", "sac", robot="spot"), EvalRow("pd", "const", robot="spot"), EvalRow("dwa", "none")]
    episodes = [{"controller": r.controller, "cbf_mode": r.cbf, "robot": r.robot, "world_set": "own",
                 "world_id": w % 50, "outcome": "collision" if w % 50 == 0 else "success", "barn_score": 0.4567,
                 "sim_time": 99.94, "wall_time": 1234.567} for r in rows for w in range(1250)]
    console, out = _console()
    report_summary(console, pd.DataFrame(episodes), rows, 12345, as_json=False)
    lines = _lines(out.getvalue())
    for label in ("MPC SAC", "PD const", "DWA"):
        line = next(line for line in lines if line.lstrip().startswith(label))
        # N, success, collision, timeout, BARN, T succ, wall: each whole on the row's line ...
        assert line.split()[-7:] == ["1250", "0.980", "0.020", "0.000", "0.457", "99.9", "1234.57"], line
        # ... and the intervals over worlds whole on the next (one world of 50 collides in all its episodes).
        below = lines[lines.index(line) + 1].split()
        assert below[-5:] == [".94-1.00", ".00-.06", ".00-.00", ".46-.46", "99.9-99.9"], below
    # A label too long for its column breaks at a space, its values still on its first line.
    assert any("(spot)" in line and "1250" not in line for line in lines)
    header = " ".join(lines)
    for word in ("N", "Success", "Coll", "Tout", "BARN", "succ", "Wall", "50 worlds"):
        assert f" {word} " in f" {header} "


def test_sweep_summary_keeps_every_value_at_80_columns() -> None:
    bounds = {"success_rate_world_low": 0.7123, "success_rate_world_high": 0.8234, "collision_rate_world_low": 0.05,
              "collision_rate_world_high": 0.2, "timeout_rate_world_low": 0.05, "timeout_rate_world_high": 0.2,
              "mean_barn_score_world_low": 0.3012, "mean_barn_score_world_high": 0.4567,
              "mean_sim_time_success_world_low": 90.04, "mean_sim_time_success_world_high": 110.46}
    summary = [{"alpha": alpha, "eval_run_id": 1000 + i, "episodes": 250, "worlds": 50, "success_rate": 0.772,
                "ci_low": 0.7123, "ci_high": 0.8234, "collision_rate": 0.12, "timeout_rate": 0.108,
                "mean_barn_score": 0.3456, "mean_sim_time_success": 100.46, "infeasible_per_episode": 12.54} | bounds
               for i, alpha in enumerate([0.05559, 0.5477, 3.0])]
    console, out = _console()
    print_summary(console, "mpc", summary, as_json=False)
    lines = _lines(out.getvalue())
    for i, alpha in enumerate(("0.05559", "0.5477", "3")):
        line = next(line for line in lines if line.lstrip().startswith(alpha + " "))
        assert line.split() == [alpha, "250", "0.77", ".71-.82", "0.12", "0.11", "0.346", "100.5", "12.5",
                                str(1000 + i)], line
        below = lines[lines.index(line) + 1].split()
        assert below == [".71-.82", ".05-.20", ".05-.20", ".30-.46", "90.0-110.5"], below
    text = " ".join(" ".join(lines).split())
    assert "Run" in text and "Inf/ep" in text and "Wilson" in text and "over worlds" in text


@pytest.mark.parametrize(
    ("comment", "expected"),
    [
        ("m, chassis length [Clearpath]", Annotation("m", "chassis length", "Clearpath")),
        ("kg [Clearpath]", Annotation("kg", "", "Clearpath")),
        ("m/s^2, |a| bound of u = [a, omega] [Clearpath]", Annotation("m/s^2", "|a| bound of u = [a, omega]",
                                                                      "Clearpath")),
        ("1/s^2", Annotation("1/s^2", "", "")),
        ("-, beams per scan [paper VI]", Annotation("-", "beams per scan", "paper VI")),
        ("m and rad, no further linearisation [ours]", Annotation("m and rad", "no further linearisation", "ours")),
        ("N m per wheel motor (bench/model_gap.py) [ours]",
         Annotation("N m", "per wheel motor (bench/model_gap.py)", "ours")),
        ("s of simulated time [BARN]", Annotation("s", "of simulated time", "BARN")),
        ("discount [paper VI]", Annotation("", "discount", "paper VI")),
        ("stage weights Q on [x, y] [ours]", Annotation("", "stage weights Q on [x, y]", "ours")),
    ],
)
def test_comment_splits_into_unit_description_source(comment: str, expected: Annotation) -> None:
    assert parse_comment(comment) == expected


def test_annotations_follow_sections_and_ignore_hashes_in_strings() -> None:
    text = '[a]\nx = 1.0  # m, first [ours]\n[a.b]\nname = "x#y"   # -, a name [BARN]\nbare = 2\n'
    assert parse_annotations(text) == {"a.x": Annotation("m", "first", "ours"),
                                       "a.b.name": Annotation("-", "a name", "BARN")}


def _row(output: str, key: str) -> list[str]:
    """The cells of `key`'s row in the config table."""
    line = next(line for line in output.splitlines() if line.startswith(f"│ {key} "))
    return [cell.strip() for cell in line.strip("│").split("│")]


def test_config_show_gives_units_and_sources() -> None:
    result = CliRunner().invoke(app, ["--set", "sac.lr=0.001", "config", "show"], env={"COLUMNS": "120"})
    assert result.exit_code == 0, result.output
    assert _row(result.output, "robot.r_v") == ["robot.r_v", "0.333", "m", "paper V-A"]
    assert _row(result.output, "zcbf.mpc.alpha_min") == ["zcbf.mpc.alpha_min", "0.1", "1/s", "ours, sweep"]
    assert _row(result.output, "robot.a_max")[2:] == ["m/s^2", "Clearpath"]
    # A value the user changed names where it came from, not the default's citation.
    assert _row(result.output, "sac.lr") == ["sac.lr", "0.001", "", "--set sac.lr=0.001"]
    described = CliRunner().invoke(app, ["config", "show", "--describe"], env={"COLUMNS": "200"})
    assert described.exit_code == 0, described.output
    assert _row(described.output, "robot.a_max")[4] == "|a| bound of u = [a, omega]"  # brackets kept


def test_config_show_at_80_columns_cuts_nothing() -> None:
    result = CliRunner().invoke(app, ["config", "show"], env={"COLUMNS": "80"})
    assert result.exit_code == 0, result.output
    text = _lines(result.output)
    assert any(line.startswith("│ planner.cautious.proximity_band ") for line in text)  # the longest key whole
    assert "1.570796326794" in result.output  # start_yaw folds onto two lines rather than ending in "…"
