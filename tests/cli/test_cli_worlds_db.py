"""`cbfsac db` and `cbfsac worlds` through Typer's CliRunner: output a user reads, errors, exit codes."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from cbfsac_cli.cli.main import app

runner = CliRunner()
BARN = Path(__file__).resolve().parents[2] / ".." / "shared" / "barn"


def _db(tmp_path: Path) -> list[str]:
    return ["--db", f"sqlite:///{tmp_path / 'store.db'}"]


def test_db_upgrade_then_stats(tmp_path: Path) -> None:
    missing = runner.invoke(app, [*_db(tmp_path), "db", "stats"])
    assert missing.exit_code == 3 and f"cbfsac {' '.join(_db(tmp_path))} db upgrade" in missing.stderr
    assert runner.invoke(app, [*_db(tmp_path), "db", "upgrade"]).exit_code == 0
    stats = runner.invoke(app, [*_db(tmp_path), "db", "stats"])
    assert stats.exit_code == 0 and "transitions" in stats.output


def test_worlds_list_test_split_json() -> None:
    result = runner.invoke(app, ["worlds", "list", "test", "--json"])
    assert result.exit_code == 0, result.output
    rows = json.loads(result.output)
    assert len(rows) == 50 and all(r["split"] == "test" and r["set"] == "own" for r in rows)
    assert {"distance_to_closest_obstacle", "tortuosity", "optimal_time_s"} <= set(rows[0])


def test_worlds_list_table_and_ranges() -> None:
    result = runner.invoke(app, ["worlds", "list", "own:0-4"])
    assert result.exit_code == 0 and "5 worlds of set 'own'" in result.output


def test_worlds_show_writes_png(tmp_path: Path) -> None:
    png = tmp_path / "w.png"
    result = runner.invoke(app, ["worlds", "show", "3", "--png", str(png)])
    assert result.exit_code == 0, result.output
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "own:3" in result.output


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["worlds", "list", "own:999"], "unknown world id(s) 999 in set 'own'"),
        (["worlds", "list", "own:3-"], "bad world spec"),
        (["worlds", "show", "test"], "worlds show takes one world"),
    ],
)
def test_world_errors_are_one_line_exit_2(args: list[str], message: str) -> None:
    result = runner.invoke(app, args)
    assert result.exit_code == 2
    assert message in result.stderr and len(result.stderr.strip().splitlines()) == 1


def test_import_barn_bad_file_names_it_and_stores_nothing(tmp_path: Path) -> None:
    src = tmp_path / "barn"
    (src / "grid_files").mkdir(parents=True)
    (src / "path_files").mkdir()
    grid = np.zeros((30, 30), dtype=np.int64)
    grid[0, :] = grid[29, :] = 1
    np.save(src / "grid_files" / "grid_1.npy", grid)
    np.save(src / "path_files" / "path_1.npy", np.array([[15, c] for c in [0, *range(30)]]))
    np.save(src / "grid_files" / "grid_2.npy", np.zeros((12, 30), dtype=np.int64))  # wrong shape
    result = runner.invoke(app, [*_db(tmp_path), "worlds", "import-barn", str(src), "--name", "mine"])
    assert result.exit_code == 2 and "grid_2.npy" in result.stderr
    assert not (tmp_path / "store.db").exists()  # every file is checked before the store is touched
    runner.invoke(app, [*_db(tmp_path), "db", "upgrade"])
    listed = runner.invoke(app, [*_db(tmp_path), "worlds", "list", "mine:all"])
    assert listed.exit_code == 2 and "not in the store" in listed.stderr


@pytest.mark.skipif(not (BARN / "grid_files").is_dir(), reason="../shared/barn is absent")
def test_import_real_barn_keeps_file_indices(tmp_path: Path) -> None:
    result = runner.invoke(app, [*_db(tmp_path), "worlds", "import-barn", str(BARN), "--name", "barn",
                                 "--test", "1-5"])
    assert result.exit_code == 0, result.output
    assert "imported 250 worlds" in result.output
    listed = json.loads(runner.invoke(app, [*_db(tmp_path), "worlds", "list", "barn:43,1", "--json"]).output)
    assert [r["id"] for r in listed] == [43, 1] and listed[1]["split"] == "test"
    shipped = np.load(BARN / "metrics_files" / "metrics_43.npy")
    assert listed[0]["tortuosity"] == pytest.approx(shipped[4], rel=1e-6)
    again = runner.invoke(app, [*_db(tmp_path), "worlds", "import-barn", str(BARN), "--name", "barn"])
    assert again.exit_code == 2 and "already exists" in again.stderr
