"""move_base's costmaps on a sensed grid: inflation costs against costmap_2d's formula, breadth-first distances,
navfn's plan, the footprint cells and the clearing recoveries' square."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from skimage.graph import MCP

from cbfsac_cli.control.interface import ScanPoints
from cbfsac_cli.dwa import costmap as cm

RES = 0.05
FOOTPRINT = cm.padded_footprint(0.42, 0.33, 0.1)
PARAMS = cm.CostmapParams(footprint=FOOTPRINT, inflation_radius=0.30, cost_scaling_factor=10.0, obstacle_range=2.5,
                          local_size=10.0)


def test_padded_footprint_radii() -> None:
    np.testing.assert_allclose(np.abs(FOOTPRINT), [[0.31, 0.265]] * 4)
    assert cm.inscribed_radius(FOOTPRINT) == pytest.approx(0.265)
    assert cm.circumscribed_radius(FOOTPRINT) == pytest.approx(math.hypot(0.31, 0.265))


def test_inflation_costs_follow_costmap_2d() -> None:
    occupied = np.zeros((21, 21), dtype=bool)
    occupied[10, 10] = True
    cost = cm.inflate(occupied, RES, PARAMS)
    assert cost[10, 10] == cm.LETHAL
    assert cost[15, 10] == cm.INSCRIBED  # 0.25 m <= the inscribed radius 0.265 m
    assert cost[16, 10] == math.floor(252 * math.exp(-10.0 * (0.30 - 0.265)))  # 0.30 m: 177
    assert cost[15, 12] == math.floor(252 * math.exp(-10.0 * (math.hypot(0.25, 0.10) - 0.265)))
    assert cost[17, 10] == cm.FREE and cost[16, 13] == cm.FREE  # 0.35 m and 0.335 m: beyond 0.30 m


def test_breadth_first_distance_counts_4_connected_steps_around_obstacles() -> None:
    passable = np.ones((5, 7), dtype=bool)
    passable[2, 0:6] = False  # a wall with a gap at column 6
    d = cm.breadth_first_distance(passable, np.array([[0, 0]]))
    assert d[1, 3] == 4.0  # |1| + |3|
    assert d[4, 0] == 6 + 4 + 6  # along to column 6, down through the gap, back to column 0
    assert np.isinf(d[2, 3])
    walled = passable.copy()
    walled[2, 6] = False
    assert np.isinf(cm.breadth_first_distance(walled, np.array([[0, 0]]))[4, 0])


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10_000), density=st.sampled_from([0.0, 0.2, 0.45]), n_sources=st.integers(1, 4))
def test_breadth_first_distance_equals_unit_cost_mcp(seed: int, density: float, n_sources: int) -> None:
    """The compiled search against skimage's minimum-cost path with unit costs (what it replaced)."""
    rng = np.random.default_rng(seed)
    passable = rng.random((int(rng.integers(1, 40)), int(rng.integers(1, 40)))) >= density
    sources = np.column_stack([rng.integers(0, passable.shape[0], n_sources),
                               rng.integers(0, passable.shape[1], n_sources)])
    with_sources = passable.copy()
    with_sources[sources[:, 0], sources[:, 1]] = True
    mcp_steps, _ = MCP(np.where(with_sources, 1.0, np.inf), fully_connected=False).find_costs(
        [tuple(s) for s in sources])
    assert np.array_equal(cm.breadth_first_distance(passable, sources), mcp_steps - 1.0)


def test_breadth_first_distance_refuses_sources_off_the_grid() -> None:
    with pytest.raises(ValueError, match="outside the 3 x 4 grid"):
        cm.breadth_first_distance(np.ones((3, 4), bool), np.array([[3, 0]]))


def test_navfn_plan_keeps_the_centre_out_of_inscribed_cells_and_fails_on_an_enclosed_goal() -> None:
    occupied = np.zeros((60, 60), dtype=bool)
    occupied[20:40, 30] = True  # a wall across the straight line
    cost = cm.inflate(occupied, RES, PARAMS)
    planner = cm.GlobalPlanner()
    cells = planner.plan(cost, (30, 5), (30, 55))
    assert cells is not None and tuple(cells[0]) == (30, 5) and tuple(cells[-1]) == (30, 55)
    assert np.all(cost[cells[:, 0], cells[:, 1]] < cm.INSCRIBED)
    assert np.all(np.abs(np.diff(cells, axis=0)) <= 1)  # 8-connected
    box = occupied.copy()
    box[25:36, 45] = box[25:36, 59] = box[25, 45:60] = box[35, 45:60] = True
    assert planner.plan(cm.inflate(box, RES, PARAMS), (30, 5), (30, 52)) is None


def test_navfn_leaves_a_start_cell_inside_the_inflation() -> None:
    occupied = np.zeros((40, 40), dtype=bool)
    occupied[20, 0:40] = True
    cost = cm.inflate(occupied, RES, PARAMS)
    start = (15, 20)  # 0.25 m from the wall: INSCRIBED, but navfn clears the robot's own cell
    assert cost[start] == cm.INSCRIBED
    cells = cm.GlobalPlanner().plan(cost, start, (5, 20))
    assert cells is not None and tuple(cells[0]) == start and tuple(cells[-1]) == (5, 20)
    assert np.all(cost[cells[1:, 0], cells[1:, 1]] < cm.INSCRIBED)
    deep = (17, 20)  # 0.15 m: its neighbours are INSCRIBED too, so the cleared cell leads nowhere
    assert cm.GlobalPlanner().plan(cost, deep, (5, 20)) is None


def test_footprint_cells_cover_the_rotated_rectangle() -> None:
    shape, origin = (40, 40), np.zeros(2)
    straight = cm.footprint_cells(np.array([1.0, 1.0, 0.0]), FOOTPRINT, origin, RES, shape)
    assert len(straight) == 12 * 10  # 0.62 x 0.53 m: 12 x 10 or so cell centres inside
    turned = cm.footprint_cells(np.array([1.0, 1.0, math.pi / 2]), FOOTPRINT, origin, RES, shape)
    assert set(map(tuple, turned)) == {(j, i) for i, j in map(tuple, straight)}


def test_clearing_forgets_obstacles_outside_the_square() -> None:
    occupied = np.zeros((100, 100), dtype=bool)
    occupied[50, 50] = occupied[50, 75] = occupied[90, 50] = True  # at 0, 1.25 and 2 m from the robot
    cleared = cm.clear_outside(occupied, np.zeros_like(occupied), np.array([2.525, 2.525]), 3.0, np.zeros(2), RES)
    assert not cleared[50, 50] and not cleared[50, 75] and cleared[90, 50]
    near = cm.within(occupied.shape, np.array([2.525, 2.525]), 2.5, np.zeros(2), RES)
    assert near[90, 50] and not near[99, 99]


# ------------------------------------------------------------------------------------------ obstacle layer
def _layer(shape: tuple[int, int] = (100, 100)) -> cm.ObstacleLayer:
    return cm.ObstacleLayer(shape, np.zeros(2), RES, obstacle_range=2.5, raytrace_range=3.0)


def _bresenham_cells(x0: int, y0: int, x1: int, y1: int, max_length: int) -> set[tuple[int, int]]:
    """costmap_2d's raytraceLine / bresenham2D written as its loop: the cells it hands its action."""
    dx, dy = x1 - x0, y1 - y0
    sx, sy = (dx > 0) - (dx < 0), (dy > 0) - (dy < 0)
    dist = math.hypot(dx, dy)
    scale = 1.0 if dist == 0.0 else min(1.0, max_length / dist)
    if abs(dx) >= abs(dy):
        da, db, step_a, step_b = abs(dx), abs(dy), (sx, 0), (0, sy)
    else:
        da, db, step_a, step_b = abs(dy), abs(dx), (0, sy), (sx, 0)
    x, y, error, cells = x0, y0, da // 2, set()
    for _ in range(min(int(scale * da), da)):
        cells.add((x, y))
        x, y, error = x + step_a[0], y + step_a[1], error + db
        if error >= da:
            x, y, error = x + step_b[0], y + step_b[1], error - da
    cells.add((x, y))
    return cells


@settings(max_examples=60, deadline=None)
@given(st.floats(0.2, 4.8), st.floats(0.2, 4.8), st.floats(-math.pi, math.pi), st.floats(0.05, 4.0))
def test_a_beam_frees_the_cells_of_costmap_2d_raytrace_line(sx: float, sy: float, angle: float, r: float) -> None:
    layer = _layer()
    layer.lethal[:] = True
    end = np.array([sx + r * math.cos(angle), sy + r * math.sin(angle)])
    layer._clear(np.array([sx, sy]), end[None, :])
    start_cell = (int(sx / RES), int(sy / RES))
    clipped = np.clip(layer._clip_to_map(np.array([sx, sy]), end[None, :])[0], 0.0, 100 * RES - 1e-3)
    end_cell = (int(clipped[0] / RES), int(clipped[1] / RES))
    expected = _bresenham_cells(*start_cell, *end_cell, max_length=60)  # ceil(3.0 m / 0.05 m)
    assert {tuple(c) for c in np.argwhere(~layer.lethal)} == expected


def test_a_scan_marks_its_near_returns_frees_what_its_beams_cross_and_keeps_the_rest() -> None:
    layer = _layer()
    layer.lethal[30, 50] = True  # an obstacle a beam now passes through (it moved, or was a false return)
    layer.lethal[95, 50] = True  # beyond raytrace_range of the sensor: no beam frees it
    layer.lethal[60, 80] = True  # off every beam
    sensor = np.array([1.0, 2.525])
    scan = ScanPoints(origin=sensor, points=np.array([[2.0, 2.525], [1.0, 4.9]]))  # 1 m ahead; 2.375 m left
    lethal = layer.update(scan, np.array([0.9, 2.525, 0.0]), FOOTPRINT)
    assert lethal[40, 50] and lethal[20, 98]  # both returns are within obstacle_range 2.5 m
    assert not lethal[30, 50] and lethal[95, 50] and lethal[60, 80]
    far = ScanPoints(origin=sensor, points=np.array([[3.8, 2.525]]))  # 2.8 m: freed up to its end, not marked
    lethal = layer.update(far, np.array([0.9, 2.525, 0.0]), FOOTPRINT)
    assert not lethal[40, 50] and not lethal[75, 50] and lethal[95, 50]


def test_the_layer_frees_the_cells_under_the_footprint_and_a_clearing_forgets_outside_the_square() -> None:
    layer = _layer()
    layer.lethal[20, 50] = layer.lethal[80, 50] = True  # under the robot at (1, 2.5); 3 m ahead of it
    empty = ScanPoints(origin=np.array([1.12, 2.5]), points=np.zeros((0, 2)))
    lethal = layer.update(empty, np.array([1.0, 2.5, 0.0]), FOOTPRINT)
    assert not lethal[20, 50] and lethal[80, 50]
    layer.clear_outside(np.array([1.0, 2.5]), 3.0)
    assert not layer.lethal.any()
