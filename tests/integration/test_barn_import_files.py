"""Reading BARN-format directories: the real data, and every kind of bad file named in the error."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cbfsac_cli.errors import UsageError
from cbfsac_cli.geometry.generator import configuration_space
from cbfsac_cli.worldset import read_barn_dir

BARN = Path(__file__).resolve().parents[2] / ".." / "shared" / "barn"


def corridor_grid() -> np.ndarray:
    grid = np.zeros((30, 30), dtype=np.int64)
    grid[[0, -1], :] = 1
    return grid


def straight_path(row: int = 15) -> np.ndarray:
    return np.array([[row, 0]] + [[row, c] for c in range(30)], dtype=np.int64)


def write_world(root: Path, i: int, cspace: bool = True, metrics: bool = True) -> None:
    for sub in ("grid_files", "path_files", "cspace_files", "metrics_files"):
        (root / sub).mkdir(parents=True, exist_ok=True)
    grid = corridor_grid()
    np.save(root / "grid_files" / f"grid_{i}.npy", grid)
    np.save(root / "path_files" / f"path_{i}.npy", straight_path())
    if cspace:
        np.save(root / "cspace_files" / f"cspace_{i}.npy", configuration_space(grid).astype(np.int64))
    if metrics:
        np.save(root / "metrics_files" / f"metrics_{i}.npy", np.arange(1.0, 6.0))


@pytest.mark.skipif(not (BARN / "grid_files").is_dir(), reason="BARN data not available")
def test_reads_real_barn() -> None:
    worlds = read_barn_dir(BARN)
    assert [w.world_id for w in worlds] == [i for i in range(300) if i % 6]
    w = worlds[0]
    assert w.key == "barn:1" and w.grid.dtype == np.uint8 and w.grid.shape == (30, 30)
    assert np.allclose(w.metrics, np.load(BARN / "metrics_files" / "metrics_1.npy"))
    assert (w.path == np.load(BARN / "path_files" / "path_1.npy")).all()


def test_good_dir_and_optional_files(tmp_path: Path) -> None:
    write_world(tmp_path, 4)
    write_world(tmp_path, 11, cspace=False, metrics=False)
    worlds = read_barn_dir(tmp_path, set_name="mine")
    assert [w.key for w in worlds] == ["mine:4", "mine:11"]
    assert (worlds[1].cspace == configuration_space(corridor_grid())).all()  # recomputed
    assert np.isnan(worlds[1].metrics).all() and worlds[0].metrics[4] == 5.0


def expect_error(root: Path, file_name: str, words: str) -> None:
    with pytest.raises(UsageError) as info:
        read_barn_dir(root)
    message = str(info.value)
    assert file_name in message and words in message, message
    assert info.value.exit_code == 2


def test_wrong_grid_shape(tmp_path: Path) -> None:
    write_world(tmp_path, 1)
    write_world(tmp_path, 2)
    np.save(tmp_path / "grid_files" / "grid_2.npy", np.zeros((30, 31), dtype=np.int64))
    expect_error(tmp_path, "grid_2.npy", "shape")


def test_float_grid(tmp_path: Path) -> None:
    write_world(tmp_path, 1)
    np.save(tmp_path / "grid_files" / "grid_1.npy", corridor_grid().astype(float))
    expect_error(tmp_path, "grid_1.npy", "dtype float64")


def test_missing_path(tmp_path: Path) -> None:
    write_world(tmp_path, 1)
    (tmp_path / "path_files" / "path_1.npy").unlink()
    expect_error(tmp_path, "path_1.npy", "missing")


def test_not_npy(tmp_path: Path) -> None:
    write_world(tmp_path, 1)
    (tmp_path / "grid_files" / "grid_3.txt").write_text("0 1")
    expect_error(tmp_path, "grid_3.txt", "not a grid_<i>.npy")


def test_unreadable(tmp_path: Path) -> None:
    write_world(tmp_path, 1)
    (tmp_path / "cspace_files" / "cspace_1.npy").write_bytes(b"not numpy at all")
    expect_error(tmp_path, "cspace_1.npy", "unreadable")


def test_pickled_object_array_is_refused(tmp_path: Path) -> None:
    write_world(tmp_path, 1)
    np.save(tmp_path / "metrics_files" / "metrics_1.npy", np.array([{"a": 1}], dtype=object))
    expect_error(tmp_path, "metrics_1.npy", "unreadable")


def test_path_through_obstacles(tmp_path: Path) -> None:
    write_world(tmp_path, 1)
    np.save(tmp_path / "path_files" / "path_1.npy", straight_path(row=1))
    expect_error(tmp_path, "path_1.npy", "blocked")


def test_all_problems_listed_and_nothing_returned(tmp_path: Path) -> None:
    for i in range(3):
        write_world(tmp_path, i)
    np.save(tmp_path / "grid_files" / "grid_0.npy", np.full((30, 30), 2))
    np.save(tmp_path / "metrics_files" / "metrics_2.npy", np.zeros(4))
    with pytest.raises(UsageError) as info:
        read_barn_dir(tmp_path)
    assert "grid_0.npy" in str(info.value) and "metrics_2.npy" in str(info.value)


def test_not_a_barn_dir(tmp_path: Path) -> None:
    expect_error(tmp_path, "grid_files", "not a BARN directory")
    (tmp_path / "grid_files").mkdir()
    expect_error(tmp_path, "grid_files", "no grid_<i>.npy")
