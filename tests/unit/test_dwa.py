"""The DWA baseline's local planner (base_local_planner's TrajectoryPlanner): rollouts and scores against hand
computation, the dynamic window and sample order, illegal and pathless rollouts, escape, oscillation flags."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from _control_helpers import DWA_PARAMS

from cbfsac_cli.dwa import costmap as cm
from cbfsac_cli.dwa import local_planner as dwa
from cbfsac_cli.dwa.local_planner import LocalMap, TrajectoryPlanner

P = DWA_PARAMS
RES = 0.05
COSTMAP = cm.CostmapParams(footprint=P.footprint, inflation_radius=0.30, cost_scaling_factor=10.0,
                           obstacle_range=2.5, local_size=10.0)


def walls(shape: tuple[int, int], origin: tuple[float, float], boxes: list[tuple[float, float, float, float]]):
    """Occupancy (first index along x) with the cells whose centres lie in the boxes (x0, y0, x1, y1) [m]."""
    x = origin[0] + (np.arange(shape[0]) + 0.5) * RES
    y = origin[1] + (np.arange(shape[1]) + 0.5) * RES
    occupied = np.zeros(shape, dtype=bool)
    for x0, y0, x1, y1 in boxes:
        occupied |= ((x > x0 - 1e-6) & (x < x1 + 1e-6))[:, None] & ((y > y0 - 1e-6) & (y < y1 + 1e-6))[None, :]
    return occupied


def local_map(occupied: np.ndarray, origin: tuple[float, float], goal_xy: tuple[float, float]) -> LocalMap:
    """Inflated costs, and path and goal distances both from the goal cell (a plan of one point)."""
    cost = cm.inflate(occupied, RES, COSTMAP)
    goal = np.array([cm.cell_of(np.array(goal_xy), np.array(origin), RES)])
    dist = cm.breadth_first_distance(cost < cm.INSCRIBED, goal)
    return LocalMap(cost=cost, path_dist=dist, goal_dist=dist, origin=np.array(origin), resolution=RES)


def test_straight_rollout_matches_the_hand_computed_points() -> None:
    # 0.5 m/s for 2 s at 0.02 m granularity: 50 points, dt = 0.04 s; from rest the first update reaches
    # min(0.5, 10 * 0.04) = 0.4 m/s, then 0.5 m/s: x_k = 0.016 + 0.02 (k - 1) for k >= 1.
    r = dwa.rollouts(np.zeros(3), np.zeros(2), np.array([0.5]), np.array([0.0]), P)
    assert r.count[0] == 50
    expected = np.concatenate([[0.0], 0.016 + 0.02 * np.arange(49)])
    np.testing.assert_allclose(r.poses[0, :50, 0], expected, atol=1e-12)
    np.testing.assert_allclose(r.poses[0, :50, 1:], 0.0, atol=1e-12)


def test_rotation_rollout_ramps_at_the_angular_acceleration_limit() -> None:
    # 1 rad/s: 50 points of dt = 0.04 s; the first update reaches 20 * 0.04 = 0.8 rad/s.
    r = dwa.rollouts(np.array([1.0, 2.0, 0.3]), np.zeros(2), np.array([0.0]), np.array([1.0]), P)
    assert r.count[0] == 50
    assert r.poses[0, 49, 2] == pytest.approx(0.3 + 0.8 * 0.04 + 48 * 0.04)
    np.testing.assert_allclose(r.poses[0, :50, :2], [[1.0, 2.0]] * 50)


def test_window_is_one_control_period_of_acceleration_and_slows_near_the_goal() -> None:
    # vx 0.3 +- 10 * 0.1, inside [0.1, 0.5]; vtheta 0.2 +- 20 * 0.1, inside +-1.57
    assert dwa.velocity_window(np.array([0.3, 0.2]), 5.0, P) == pytest.approx((0.1, 0.5, -1.57, 1.57))
    fast = replace(P, sim_period=0.01)
    assert dwa.velocity_window(np.array([0.3, 0.2]), 5.0, fast) == pytest.approx((0.2, 0.4, 0.0, 0.4))
    # 0.4 m from the local goal: max_vel_x = 0.4 / sim_time
    assert dwa.velocity_window(np.array([0.3, 0.0]), 0.4, P)[1] == pytest.approx(0.2)


def test_samples_follow_create_trajectories_order() -> None:
    window = (0.1, 0.5, -1.0, 0.9)
    vx, vtheta = dwa.forward_samples(window, P)
    assert vx.size == 6 * 20
    np.testing.assert_allclose(vx[:20], 0.1)
    assert vtheta[0] == 0.0 and vtheta[1] == -1.0 and vtheta[19] == pytest.approx(-1.0 + 18 * 0.1)
    assert vx[-1] == pytest.approx(0.5)
    raw, limited = dwa.rotation_samples(window, P)
    assert raw.size == 20 and raw[-1] == pytest.approx(0.9)
    assert np.all(np.abs(limited) >= P.min_in_place_vel_theta - 1e-12)  # min_in_place_vel_theta holds
    assert limited[10] == pytest.approx(-P.min_in_place_vel_theta)  # raw 0 counts as a turn to the right
    assert limited[11] == pytest.approx(P.min_in_place_vel_theta)  # raw 0.1


def _open_map(cost: np.ndarray | None = None) -> LocalMap:
    """60 x 80 cells from (0, 0); path distance 2 cells everywhere, goal distance 80 - j (the goal row beyond)."""
    cost = np.zeros((60, 80), dtype=np.uint8) if cost is None else cost
    goal = np.broadcast_to(80.0 - np.arange(80), (60, 80)).copy()
    return LocalMap(cost=cost, path_dist=np.full((60, 80), 2.0), goal_dist=goal, origin=np.zeros(2),
                    resolution=RES)


def _straight() -> dwa.Rollouts:
    """0.5 m/s along +y from (1.5, 0.5) already at speed: points 0.02 m apart, the last at y = 1.48 (row 29)."""
    return dwa.rollouts(np.array([1.5, 0.5, math.pi / 2]), np.array([0.5, 0.0]), np.array([0.5]), np.array([0.0]), P)


def test_score_is_the_weighted_sum_at_the_last_point() -> None:
    cost = np.zeros((60, 80), dtype=np.uint8)
    cost[35, 20] = 100  # under the right edge of the outline (x = 1.765 m) as it passes y = 1.0-1.05 m
    score = dwa.score(_straight(), _open_map(cost), P)
    # meter scoring: 0.75 * 0.05 * 2 cells + 1.0 * 0.05 * (80 - 29) cells + 0.1 * 100 (the cost is not rescaled)
    assert score[0] == pytest.approx(0.075 + 2.55 + 10.0)
    old = replace(P, scale_occdist=True)  # the pre-Melodic reconfigure: 0.1 * 0.05 * 100
    assert dwa.score(_straight(), _open_map(cost), old)[0] == pytest.approx(0.075 + 2.55 + 0.5)


def test_a_lethal_cell_under_the_outline_is_illegal_and_an_unreachable_cell_has_no_path() -> None:
    cost = np.zeros((60, 80), dtype=np.uint8)
    cost[30, 32] = dwa.LETHAL  # 1.6-1.65 m ahead: the front edge (0.31 m ahead of the centre) reaches it
    assert dwa.score(_straight(), _open_map(cost), P)[0] == dwa.ILLEGAL
    lost = _open_map()
    lost.goal_dist[30, 25] = np.inf  # the centre crosses it at y = 1.25 m
    assert dwa.score(_straight(), lost, P)[0] == dwa.NO_PATH
    # both: the first failing point decides (the front edge meets the cell at 1.6 m when the centre is at 1.29 m)
    late, early = _open_map(cost), _open_map(cost)
    late.goal_dist[30, 28] = np.inf  # the centre reaches it at y = 1.40 m, after the hit
    early.goal_dist[30, 20] = np.inf  # at y = 1.00 m, before the hit
    assert dwa.score(_straight(), late, P)[0] == dwa.ILLEGAL
    assert dwa.score(_straight(), early, P)[0] == dwa.NO_PATH


DEAD_END_ORIGIN = (0.0, -1.5)
DEAD_END_POSE = np.array([1.5, 1.0, math.pi / 2])


def dead_end() -> LocalMap:
    """A corridor 0.65 m between wall cell centres (the padded footprint's 0.53 m fits, its 0.82 m diagonal
    does not turn) closed 0.375 m ahead of the robot; the goal behind it."""
    occupied = walls((60, 90), DEAD_END_ORIGIN, [(1.175, -0.5, 1.175, 1.4), (1.825, -0.5, 1.825, 1.4),
                                                 (1.175, 1.375, 1.825, 1.375)])
    return local_map(occupied, DEAD_END_ORIGIN, (1.5, -1.2))


def test_backs_up_in_a_dead_end_and_stops_escaping_after_escape_reset_dist() -> None:
    planner, local = TrajectoryPlanner(P), dead_end()
    choice = planner.find_best(DEAD_END_POSE, np.zeros(2), local, 5.0)
    assert (choice.kind, choice.vx, choice.vtheta) == ("escape", P.escape_vel, 0.0) and choice.valid
    assert planner.state.escaping
    again = planner.find_best(DEAD_END_POSE, np.array([-0.3, 0.0]), local, 5.0)
    assert again.kind == "escape" and planner.state.escaping  # no forward samples while escaping
    backed = DEAD_END_POSE - np.array([0.0, 0.11, 0.0])  # 0.11 m back > escape_reset_dist
    planner.find_best(backed, np.array([-0.5, 0.0]), local, 5.0)
    assert not planner.state.escaping


def test_no_escape_without_a_path_to_the_goal() -> None:
    local = dead_end()
    i, j = cm.cell_of(DEAD_END_POSE[:2], local.origin, RES)
    local.goal_dist[i, j] = np.inf  # the robot's own cell cannot reach the local goal
    planner = TrajectoryPlanner(P)
    choice = planner.find_best(DEAD_END_POSE, np.zeros(2), local, 5.0)
    assert choice.kind == "escape" and choice.cost == dwa.NO_PATH and not choice.valid
    assert not planner.state.escaping


def _facing_a_wall() -> tuple[np.ndarray, LocalMap]:
    """A wall 0.475 m ahead of the robot (its corners turn clear of it, nothing moves forward 0.2 m) and the goal
    2 m to its left."""
    occupied = walls((100, 100), (0.0, 0.0), [(0.5, 2.975, 4.5, 2.975)])
    return np.array([2.5, 2.5, math.pi / 2]), local_map(occupied, (0.0, 0.0), (0.5, 2.5))


def test_rotates_toward_the_goal_unless_that_direction_is_barred() -> None:
    pose, local = _facing_a_wall()
    planner = TrajectoryPlanner(P)
    free = planner.find_best(pose, np.zeros(2), local, 2.0)
    assert free.kind == "rotate" and free.vtheta > 0.0  # counter-clockwise, toward the goal
    barred = TrajectoryPlanner(P)
    for _ in range(2):  # two turns to the right in a row set stuck_right: left turns are barred
        barred._after_legal(pose, dwa.Choice(0.0, -0.5, 1.0, "rotate"))
    assert barred.state.stuck_right and not barred.state.stuck_left
    choice = barred.find_best(pose, np.zeros(2), local, 2.0)
    assert choice.kind == "rotate" and choice.vtheta < 0.0
    moved = pose - np.array([0.0, 0.06, 0.0])  # 0.06 m from where it last rotated: the flags reset
    barred.find_best(moved, np.zeros(2), local, 2.0)
    assert not barred.state.stuck_right


def _numpy_outline_cost(poses: np.ndarray, local: LocalMap, footprint: np.ndarray) -> np.ndarray:
    """outline_cost as whole-array numpy (what the compiled loop replaced), kept as the reference."""
    ring = (dwa.outline_points(footprint, local.resolution) / local.resolution).astype(np.float32)
    border = int(np.ceil(np.abs(ring).max())) + 2
    grid = dwa._padded(local.cost, dwa.OFF_MAP, np.uint8, border)
    nx, ny = grid.shape
    cx = np.clip((poses[:, 0] - local.origin[0]) / local.resolution + border, border - 1, nx - border)
    cy = np.clip((poses[:, 1] - local.origin[1]) / local.resolution + border, border - 1, ny - border)
    c, s = np.cos(poses[:, 2]).astype(np.float32)[:, None], np.sin(poses[:, 2]).astype(np.float32)[:, None]
    ix = (cx.astype(np.float32)[:, None] + c * ring[:, 0] - s * ring[:, 1]).astype(np.int32)
    iy = (cy.astype(np.float32)[:, None] + s * ring[:, 0] + c * ring[:, 1]).astype(np.int32)
    return grid.ravel()[ix * ny + iy].max(axis=1)


@pytest.mark.parametrize("seed", range(5))
def test_outline_cost_equals_the_whole_array_form(seed: int) -> None:
    rng = np.random.default_rng(seed)
    occupied = rng.random((120, 120)) < 0.01
    local = local_map(occupied, (-3.0, -3.0), (2.5, 2.5))
    # poses on, near and off the local costmap, any heading
    poses = np.column_stack([rng.uniform(-4.0, 4.0, 2000), rng.uniform(-4.0, 4.0, 2000),
                             rng.uniform(-math.pi, math.pi, 2000)])
    got = dwa.outline_cost(poses, local, P.footprint)
    assert got.dtype == np.uint8
    assert np.array_equal(got, _numpy_outline_cost(poses, local, P.footprint))
    assert (got >= cm.LETHAL).any() and (got < cm.LETHAL).any()
