"""BARN difficulty metrics: hand cases, invariants, and the shipped BARN metrics as ground truth."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from cbfsac_cli.geometry.metrics import (
    average_visibility,
    barn_metrics,
    characteristic_dimension,
    dispersion,
    distance_to_closest_obstacle,
    tortuosity,
)

BARN = Path(__file__).resolve().parents[2] / ".." / "shared" / "barn"
#: Largest relative error allowed against BARN's shipped metrics (float round-off only).
BARN_RTOL = 1e-9


def corridor(rows: int = 9, cols: int = 12) -> np.ndarray:
    """Free corridor between blocked first and last rows."""
    cs = np.zeros((rows, cols), dtype=np.uint8)
    cs[[0, -1], :] = 1
    return cs


def test_corridor_values_by_hand() -> None:
    cs = corridor()  # free rows 1..7, blocked rows 0 and 8
    r, c = 4, 5
    assert distance_to_closest_obstacle(cs)[r, c] == 4.0
    # vertical rays: 4 free cells (self + 3) each way; horizontal rays leave the map (ignored);
    # diagonal rays: 4 free cells before the walls; mean 4 -> 4
    assert average_visibility(cs)[r, c] == 4
    # vertical axis: 3 + 3 cells; diagonals: 3 + 3 steps of sqrt 2; horizontal: 5 + 6 -> min 6
    assert characteristic_dimension(cs)[r, c] == pytest.approx(6.0)
    # next to the top wall: the rays pointing up hit it, except the knight rays (-2, -1) and (-2, 1), which
    # jump over it out of the map -> 2 runs of hits on the ring -> 4 changes
    assert dispersion(cs)[1, 5] == 4


def test_dispersion_reach_follows_barn() -> None:
    # 6 free rows above the middle of a 15-row corridor: no ray reaches a wall
    assert dispersion(corridor(rows=15))[7, 6] == 0
    # 5 free rows: only BARN's long knight rays (-2, -1) and (-2, 1) (3 steps, 6 rows) reach the top wall;
    # they are not neighbours on the ring -> 4 changes
    assert dispersion(corridor(rows=13))[6, 6] == 4


def test_tortuosity() -> None:
    straight = np.array([[3, 0], [3, 0], [3, 1], [3, 2], [3, 3]])
    assert tortuosity(straight) == pytest.approx(1.0)
    bent = np.array([[0, 0], [1, 1], [2, 2], [1, 3], [0, 4]])
    assert tortuosity(bent) == pytest.approx(4 * np.sqrt(2) / 4)


@settings(max_examples=40, deadline=None)
@given(arrays(np.uint8, (12, 12), elements=st.integers(0, 1)))
def test_field_invariants(cs: np.ndarray) -> None:
    free = cs == 0
    disp = dispersion(cs)
    assert (disp % 2 == 0).all()  # changes around a closed ring come in pairs
    assert ((disp >= 0) & (disp <= 16)).all()
    assert (characteristic_dimension(cs)[free] >= 0).all()
    assert (distance_to_closest_obstacle(cs)[free] >= 1).all() or cs.sum() == 0
    vis = average_visibility(cs)
    assert (vis[~free] == 0).all()


def barn_ids() -> list[int]:
    return sorted(int(p.stem.split("_")[1]) for p in (BARN / "metrics_files").glob("metrics_*.npy"))


@pytest.mark.skipif(not (BARN / "metrics_files").is_dir(), reason="BARN data not available")
def test_matches_shipped_barn_metrics() -> None:
    ids = barn_ids()
    assert len(ids) > 200
    errors = []
    for i in ids:
        cs = np.load(BARN / "cspace_files" / f"cspace_{i}.npy")
        path = np.load(BARN / "path_files" / f"path_{i}.npy")
        expected = np.load(BARN / "metrics_files" / f"metrics_{i}.npy")
        errors.append(np.abs(barn_metrics(cs, path) - expected) / np.abs(expected))
    worst = np.max(errors, axis=0)
    assert (worst < BARN_RTOL).all(), f"worst relative error per metric {worst}"
