"""BARN cellular-automaton generator, A* reference paths, the shipped project set and its split."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from cbfsac_cli.geometry import generator as gen
from cbfsac_cli.geometry.astar import HEADINGS, astar_path
from cbfsac_cli.geometry.metrics import barn_metrics
from cbfsac_cli.worldset import load_project_worlds, project_manifest, project_split

BARN = Path(__file__).resolve().parents[2] / ".." / "shared" / "barn"
SEED = 7
#: A few worlds of every fill probability (ids 0-74: p = 0.15, ..., 225-299: p = 0.30).
SAMPLE_IDS = (0, 40, 90, 140, 160, 230)


def naive_neighbours(grid: np.ndarray) -> np.ndarray:
    rows, cols = grid.shape
    out = np.zeros_like(grid, dtype=int)
    for r in range(rows):
        for c in range(cols):
            for i in (r - 1, r, r + 1):
                for j in (c - 1, c, c + 1):
                    if (i, j) == (r, c):
                        continue
                    if i < 0 or i >= rows:
                        out[r, c] += 1  # beyond the side walls: filled
                    elif 0 <= j < cols:
                        out[r, c] += grid[i, j]  # beyond the open ends: free
    return out


@settings(max_examples=30, deadline=None)
@given(arrays(np.uint8, (7, 9), elements=st.integers(0, 1)))
def test_filled_neighbours_matches_definition(grid: np.ndarray) -> None:
    assert (gen.filled_neighbours(grid) == naive_neighbours(grid)).all()


def test_smoothing_rule() -> None:
    grid = np.zeros((5, 5), dtype=np.uint8)
    grid[[0, -1], :] = 1
    grid[2, 2] = 1
    grid[1, 1] = grid[1, 3] = grid[3, 1] = grid[3, 3] = 1
    out = gen.smoothing_step(grid)
    assert out[2, 2] == 1  # 4 diagonal neighbours: unchanged (filled)
    lone = np.zeros((5, 5), dtype=np.uint8)
    lone[[0, -1], :] = 1
    lone[2, 2] = 1
    assert gen.smoothing_step(lone)[2, 2] == 0
    assert (gen.smoothing_step(lone)[[0, -1], :] == 1).all()  # side walls survive


def test_configuration_space_is_5x5_dilation() -> None:
    grid = np.zeros((30, 30), dtype=np.uint8)
    grid[10, 0] = 1
    cs = gen.configuration_space(grid)
    assert cs.sum() == 5 * 3  # clipped at the map edge
    assert cs[8:13, 0:3].all()


@pytest.mark.skipif(not (BARN / "grid_files").is_dir(), reason="BARN data not available")
def test_configuration_space_matches_barn() -> None:
    for i in (1, 2, 3, 101, 299):
        grid = np.load(BARN / "grid_files" / f"grid_{i}.npy")
        assert (gen.configuration_space(grid) == np.load(BARN / "cspace_files" / f"cspace_{i}.npy")).all()


def assert_valid_path(cspace: np.ndarray, path: np.ndarray) -> None:
    assert (path[0] == path[1]).all(), "first point repeated, as in BARN's path files"
    assert path[0, 1] == 0 and path[-1, 1] == cspace.shape[1] - 1
    assert not cspace[path[:, 0], path[:, 1]].any()
    steps = np.diff(path[1:], axis=0)
    assert (np.abs(steps).max(axis=1) == 1).all(), "8-connected unit steps"


def test_astar_straight_and_blocked() -> None:
    cs = np.zeros((9, 12), dtype=np.uint8)
    cs[[0, -1], :] = 1
    path = astar_path(cs, (4, 0), (4, 11))
    assert path is not None and len(path) == 12 and (path[:, 0] == 4).all()
    cs[:, 6] = 1
    assert astar_path(cs, (4, 0), (4, 11)) is None


def test_astar_no_corner_cutting_and_turn_limit() -> None:
    cs = np.zeros((6, 6), dtype=np.uint8)
    cs[2, 3] = cs[3, 2] = 1  # the diagonal (2,2) -> (3,3) squeezes between two blocked cells
    path = astar_path(cs, (2, 2), (3, 3))
    assert path is not None and len(path) > 2
    headings = [HEADINGS.index(tuple(int(x) for x in step)) for step in np.diff(path, axis=0)]
    for a, b in zip(headings, headings[1:], strict=False):
        assert min((a - b) % 8, (b - a) % 8) <= 1, "turns of at most 45 degrees"


@pytest.fixture(scope="module")
def sample_worlds() -> list[gen.GeneratedWorld]:
    return gen.generate_world_set(SEED, list(SAMPLE_IDS))


def test_generated_worlds_are_valid(sample_worlds: list[gen.GeneratedWorld]) -> None:
    for w in sample_worlds:
        assert (w.fill, w.smoothing) == gen.parameters_of(w.world_id)
        assert w.grid.shape == (30, 30) and (w.grid[[0, -1], :] == 1).all()
        assert (w.cspace == gen.configuration_space(w.grid)).all()
        assert_valid_path(w.cspace, w.path)
        assert np.allclose(w.metrics, barn_metrics(w.cspace, w.path))


def test_same_seed_same_world_alone(sample_worlds: list[gen.GeneratedWorld]) -> None:
    again = gen.generate_world(SEED, SAMPLE_IDS[2])
    first = sample_worlds[2]
    assert (again.grid == first.grid).all() and (again.path == first.path).all()


def test_different_seed_different_worlds() -> None:
    a = gen.generate_world(SEED, 0)
    b = gen.generate_world(SEED + 1, 0)
    assert not (a.grid == b.grid).all()


def test_shipped_set_regenerates_from_its_seed(sample_worlds: list[gen.GeneratedWorld]) -> None:
    manifest = project_manifest()
    assert manifest["seed"] == SEED and manifest["generator_version"] == gen.GENERATOR_VERSION
    shipped = {w.world_id: w for w in load_project_worlds()}
    for w in sample_worlds:
        assert (shipped[w.world_id].grid == w.grid).all()
        assert (shipped[w.world_id].path == w.path).all()


def test_shipped_set_is_complete_and_connected() -> None:
    worlds = load_project_worlds()
    assert [w.world_id for w in worlds] == list(range(gen.N_WORLDS))
    for w in worlds:
        assert w.set_name == "own" and w.key == f"own:{w.world_id}"
        assert (w.cspace == gen.configuration_space(w.grid)).all()
        assert_valid_path(w.cspace, w.path)
    for k in (0, 150, 299):
        assert np.allclose(worlds[k].metrics, barn_metrics(worlds[k].cspace, worlds[k].path))


def test_shipped_split() -> None:
    split = project_split()
    train, test = set(split["train"]), set(split["test"])
    assert len(split["train"]) == len(train) == 40 and len(split["test"]) == len(test) == 50
    assert not train & test and train | test <= set(range(gen.N_WORLDS))
    pairs = {k: k // gen.WORLDS_PER_PAIR for k in range(gen.N_WORLDS)}
    for name, ids, low in (("train", train, 3), ("test", test, 4)):
        counts = np.bincount([pairs[k] for k in ids], minlength=len(gen.PARAMETER_PAIRS))
        assert counts.min() >= low, f"{name} covers every (p, s) pair evenly: {counts}"


def test_stratified_split_spreads_over_difficulty() -> None:
    difficulty = np.arange(300, dtype=float)
    groups = np.arange(300) // 25
    split = gen.stratified_split(difficulty, groups, np.random.default_rng(0))
    assert len(split["train"]) == 40 and len(split["test"]) == 50
    assert not set(split["train"]) & set(split["test"])
    within = [k % 25 for k in split["test"]]
    assert min(within) < 8 and max(within) > 17, "easy and hard worlds of a pair both drawn"
    with pytest.raises(ValueError):
        gen.stratified_split(difficulty[:20], groups[:20], np.random.default_rng(0))


def test_difficulty_scores_order() -> None:
    easy = [4.0, 8.0, 1.0, 10.0, 1.0]
    hard = [1.5, 2.0, 6.0, 1.0, 1.6]
    mid = [2.5, 5.0, 3.0, 4.0, 1.2]
    scores = gen.difficulty_scores(np.array([easy, hard, mid]))
    assert scores[0] < scores[2] < scores[1]
    assert math.isclose(scores.mean(), 0.0, abs_tol=1e-12)
