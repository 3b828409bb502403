"""BARN grid -> metres: cylinders, hidden cells, walls, start/goal, Challenge path length and score."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from cbfsac_cli.geometry import barn

BARN = Path(__file__).resolve().parents[2] / ".." / "shared" / "barn"


def hand_grid() -> np.ndarray:
    grid = np.zeros((30, 30), dtype=np.uint8)
    grid[[0, -1], :] = 1
    grid[10:13, 5:8] = 1  # a 3x3 block: its centre (11, 6) is hidden
    grid[20, 20] = 1
    return grid


def test_cylinders_of_hand_grid() -> None:
    grid = hand_grid()
    geo = barn.world_geometry(grid)
    assert len(geo.cylinders) == 2 * 30 + 8 + 1
    centres = {(round(x, 6), round(y, 6)) for x, y in geo.cylinders}
    assert (round(-4.425 + 0.15 * 20, 6), round(5.175 + 0.15 * 20, 6)) in centres
    assert (round(-4.425 + 0.15 * 11, 6), round(5.175 + 0.15 * 6, 6)) not in centres  # hidden
    assert (round(-4.425, 6), round(5.175, 6)) in centres  # border cells always carry one
    assert (round(-0.075, 6), round(5.175 + 0.15 * 29, 6)) in centres
    assert geo.cylinder_radius == 0.075 and geo.cylinder_height == 1.0


def test_border_cells_never_hidden() -> None:
    full = np.ones((30, 30), dtype=np.uint8)
    hidden = barn.hidden_cells(full)
    assert hidden.sum() == 28 * 28 and not hidden[[0, -1], :].any() and not hidden[:, [0, -1]].any()


def test_walls_start_goal_bounds() -> None:
    geo = barn.world_geometry(hand_grid())
    assert geo.start == pytest.approx((-2.25, 3.0, np.pi / 2))
    assert geo.goal == (-2.25, 13.0)
    xmin, ymin, xmax, ymax = geo.bounds
    assert xmin < -4.5 and xmax > 0.0 and ymin < 0.0 and ymax > 13.0
    back, left, right = geo.walls
    assert geo.wall_thickness == pytest.approx(0.15)
    # boxes along the segments cover BARN's wall cylinders (back wall y = 0.075, x = -4.425..-0.075)
    assert back[:, 1] == pytest.approx([0.075, 0.075]) and back[:, 0] == pytest.approx([-4.5, 0.0])
    assert left[:, 0] == pytest.approx([-4.425, -4.425]) and right[:, 0] == pytest.approx([-0.075, -0.075])
    # side walls (cylinders at y = 0.225..5.025) run on into the first cylinder of grid rows 0 / 29
    assert left[:, 1] == pytest.approx([0.075, 5.175]) and right[:, 1] == pytest.approx([0.075, 5.175])


def test_score() -> None:
    assert barn.barn_score(False, 10.0, 5.0) == 0.0
    assert barn.barn_score(True, 5.0, 5.0) == pytest.approx(0.5)  # faster than 2 OT: clipped
    assert barn.barn_score(True, 100.0, 5.0) == pytest.approx(0.125)
    assert barn.barn_score(True, 20.0, 5.0) == pytest.approx(0.25)


def test_optimal_time_is_length_over_2_m_per_s() -> None:
    path_m = np.array([[0.0, 0.0], [3.0, 4.0], [3.0, 10.0]])
    assert barn.optimal_time(path_m) == pytest.approx(5.5)


@pytest.mark.skipif(not (BARN / "barn_summary.csv").is_file(), reason="BARN data not available")
def test_challenge_path_length_matches_summary() -> None:
    with open(BARN / "barn_summary.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    for row in rows[::10]:
        path = np.load(BARN / "path_files" / f"path_{row['world_idx']}.npy")
        route = barn.challenge_path_m(path)
        assert barn.path_length(route) == pytest.approx(float(row["challenge_path_length_m"]), abs=1e-4)
        assert barn.optimal_time(route) == pytest.approx(float(row["challenge_optimal_time_s"]), abs=1e-4)
