"""Receding-horizon planner on the sensed grid: search, C2 trajectory within limits, replanning, t* and rho."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _control_helpers import disc_grid, planner_params
from hypothesis import given, settings
from hypothesis import strategies as st

from cbfsac_cli.planning.planner import GridView, Planner
from cbfsac_cli.planning.progress import progress, route_speed, t_star
from cbfsac_cli.planning.search import build_search_grid, coarsen
from cbfsac_cli.planning.smoothing import truncate_polyline
from cbfsac_cli.planning.trajectory import SpeedLimits, Trajectory, speed_profile

START = np.array([0.0, 0.0, math.pi / 2, 0.0])
GOAL = np.array([0.0, 13.0])  # beyond the mapped y range, as in BARN
P = planner_params()


def _grid_distance(grid: GridView, points: np.ndarray) -> np.ndarray:
    cells = np.argwhere(grid.occupied)
    centres = grid.origin + (cells + 0.5) * grid.resolution
    return np.min(np.linalg.norm(points[:, None, :] - centres[None], axis=2), axis=1) - 0.5 * grid.resolution


def _check_limits(traj: Trajectory) -> None:
    times = np.linspace(traj.t0, traj.t_final, 160)
    speed = np.array([traj.speed(t) for t in times])
    assert speed.max() <= P.v_ref * 1.05
    assert max(abs(traj.a_r(t)) for t in times) <= P.a_ref * 1.2
    assert max(abs(traj.omega_r(t)) for t in times) <= P.omega_max * 1.1


def test_open_map_heads_straight_for_a_goal_beyond_the_map() -> None:
    grid = GridView(np.zeros((100, 210), bool), np.array([-2.5, -1.0]), 0.05)  # map ends at y = 9.5
    planner = Planner(P, GOAL)
    traj = planner.update(START, grid, 0.0)
    assert planner.status.replanned and planner.status.reason == "start" and not traj.fallback
    np.testing.assert_allclose(traj.position(0.0), START[:2], atol=1e-3)
    assert traj.duration == pytest.approx(P.horizon_s)
    end = traj.position(traj.t_final)
    assert abs(end[0]) < 0.05 and 3.0 < end[1] < P.v_ref * P.horizon_s
    _check_limits(traj)


def test_path_goes_around_obstacles_with_clearance() -> None:
    grid = disc_grid(np.array([[0.0, 2.5], [-1.2, 5.0], [1.0, 5.5]]), radius=0.4)
    planner = Planner(planner_params(horizon_s=12.0), np.array([0.0, 8.0]))
    traj = planner.update(START, grid, 0.0)
    assert not traj.fallback
    _, points = traj.sample(0.05)
    assert _grid_distance(grid, points).min() > 0.25  # through the gaps, not across a disc
    np.testing.assert_allclose(traj.position(traj.t_final), [0.0, 8.0], atol=0.05)
    assert traj.speed(traj.t_final) < 0.05  # stops at the goal
    _check_limits(traj)


def test_start_inside_the_inflation_searches_from_the_nearest_free_cell() -> None:
    grid = disc_grid(np.array([[0.45, 0.0]]), radius=0.2)  # robot 0.25 m from the disc surface
    planner = Planner(P, GOAL)
    traj = planner.update(START, grid, 0.0)
    assert planner.status.start_moved and not traj.fallback
    np.testing.assert_allclose(traj.position(0.0), START[:2], atol=1e-3)


def test_unreachable_goal_falls_back_to_a_flagged_straight_line() -> None:
    angles = np.linspace(0.0, 2 * math.pi, 80, endpoint=False)
    ring = 1.5 * np.column_stack([np.cos(angles), np.sin(angles)])
    planner = Planner(P, GOAL)
    traj = planner.update(START, disc_grid(ring, radius=0.15), 0.0)
    assert traj.fallback and planner.status.fallback and planner.failures == 1
    _, points = traj.sample(0.1)
    assert np.abs(points[:, 0]).max() < 1e-6  # straight at the goal


def test_replans_at_the_fixed_rate_and_at_once_when_blocked() -> None:
    grid = GridView(np.zeros((100, 210), bool), np.array([-2.5, -1.0]), 0.05)
    planner = Planner(P, GOAL)
    first = planner.update(START, grid, 0.0)
    assert planner.update(START, grid, 0.1) is first and not planner.status.replanned
    assert planner.update(START, grid, 0.5) is not first and planner.status.reason == "rate"
    current = planner.trajectory
    blocked = disc_grid(np.array([[0.0, 3.0]]), radius=0.3)  # newly seen, right on the path
    new = planner.update(START, blocked, 0.6)
    assert planner.status.reason == "blocked" and new is not current
    _, points = new.sample(0.05)
    assert _grid_distance(blocked, points).min() > 0.25


def test_coarsen_keeps_every_occupied_cell() -> None:
    occupied = np.zeros((7, 5), bool)
    occupied[6, 4] = True
    coarse = coarsen(occupied, 2)
    assert coarse.shape == (4, 3) and coarse[3, 2] and coarse.sum() == 1


def test_search_grid_blocks_the_inflation_and_penalises_nearby_cells() -> None:
    grid = disc_grid(np.array([[0.0, 4.0]]), radius=0.3)
    sg = build_search_grid(grid.occupied, grid.origin, grid.resolution, 0.1, 0.35, 2.0, 0.5)
    near = sg.to_cell(np.array([0.0, 4.0 - 0.3 - 0.2]))
    mid = sg.to_cell(np.array([0.0, 4.0 - 0.3 - 0.6]))
    far = sg.to_cell(np.array([0.0, 0.0]))
    assert sg.blocked[near] and not sg.blocked[mid]
    assert 1.0 < sg.cost[mid] < 3.0 and sg.cost[far] == 1.0


def test_truncate_polyline_cuts_at_length() -> None:
    pts, cut = truncate_polyline(np.array([[0.0, 0.0], [0.0, 2.0], [2.0, 2.0]]), 3.0)
    assert cut and np.allclose(pts[-1], [1.0, 2.0])
    assert not truncate_polyline(pts, 10.0)[1]


@settings(max_examples=40, deadline=None)
@given(
    kappa=st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=60),
    v0=st.floats(0.0, 2.0),
    ds=st.floats(0.01, 0.2),
)
def test_speed_profile_respects_every_limit(kappa: list[float], v0: float, ds: float) -> None:
    limits = SpeedLimits(v_max=1.5, a_max=1.5, a_lat_max=1.5, omega_max=1.8)
    k = np.asarray(kappa)
    s = ds * np.arange(k.size)
    v = speed_profile(s, k, v0, 0.0, limits)
    assert v[-1] == 0.0 and np.all(v >= 0.0) and np.all(v <= limits.v_max + 1e-12)
    curv_ok = v[1:] ** 2 * np.abs(k[1:]) <= limits.a_lat_max + 1e-9
    assert np.all(curv_ok) and np.all(v[1:] * np.abs(k[1:]) <= limits.omega_max + 1e-9)
    assert np.all(np.abs(np.diff(v**2)) <= 2 * limits.a_max * ds + 1e-9)


def _straight(duration: float = 4.0, speed: float = 1.0) -> Trajectory:
    t = np.linspace(0.0, duration, 81)
    return Trajectory.from_samples(10.0, t, np.column_stack([speed * t, np.zeros_like(t)]))


@settings(max_examples=40, deadline=None)
@given(tau=st.floats(0.0, 4.0), offset=st.floats(-1.0, 1.0))
def test_t_star_projects_onto_the_trajectory(tau: float, offset: float) -> None:
    traj = _straight()
    xy = np.array([tau, offset])
    assert t_star(traj, xy) == pytest.approx(10.0 + tau, abs=1e-3)
    assert progress(traj, xy) == pytest.approx(tau / 4.0, abs=1e-3)


def test_progress_is_clamped_to_the_trajectory() -> None:
    traj = _straight()
    assert progress(traj, np.array([-3.0, 0.5])) == 0.0
    assert progress(traj, np.array([9.0, -0.5])) == 1.0


@settings(max_examples=100, deadline=None)
@given(v=st.floats(-2.0, 2.0), theta=st.floats(-math.pi, math.pi), y=st.floats(-1.0, 1.0))
def test_route_speed_is_the_speed_along_the_reference(v: float, theta: float, y: float) -> None:
    """The reward's progress rate: v cos(theta - theta_r) / v_max on a straight reference along +x, beside it
    too; 0 at rest or across the route, negative backwards, never beyond [-1, 1]."""
    rate = route_speed(_straight(), np.array([1.5, y, theta, v]), v_max=2.0)
    assert rate == pytest.approx(v * math.cos(theta) / 2.0, abs=1e-9)
    assert -1.0 <= rate <= 1.0


def test_route_speed_follows_a_curve() -> None:
    t = np.linspace(0.0, math.pi, 200)
    traj = Trajectory.from_samples(0.0, t, np.column_stack([np.cos(t), np.sin(t)]))  # half circle, 1 rad/s
    # at the top of the circle the route heads -x: driving -x at 1 m/s is full progress, +x is backwards
    assert route_speed(traj, np.array([0.0, 1.1, math.pi, 1.0]), v_max=1.0) == pytest.approx(1.0, abs=1e-3)
    assert route_speed(traj, np.array([0.0, 1.1, 0.0, 1.0]), v_max=1.0) == pytest.approx(-1.0, abs=1e-3)


def test_t_star_on_a_curve_finds_the_closest_point() -> None:
    t = np.linspace(0.0, math.pi, 200)
    traj = Trajectory.from_samples(0.0, t, np.column_stack([np.cos(t), np.sin(t)]))  # half circle, 1 rad/s
    assert t_star(traj, np.array([0.0, 3.0])) == pytest.approx(math.pi / 2, abs=1e-3)


def test_a_stuck_robot_gets_a_route_its_barrier_admits() -> None:
    """A 0.6 m gap: the agile inflation (0.22 m) routes through it, which a ZCBF of radius 0.383 m cannot pass.
    After stuck_time at one spot the planner replans at once, and searches with stuck_inflation from then on:
    the detour around the wall, which keeps 0.4 m from every obstacle."""
    # a wall of discs across y = 4 from x = -2.5 to 2.5 with one 0.6 m gap at x = 0 (disc edges at +-0.3)
    xs = [x for x in np.arange(-2.4, 2.45, 0.1) if abs(x) > 0.35 + 0.05]
    centres = np.array([[x, 4.0] for x in xs] + [[-1.9, 6.5]])
    grid = disc_grid(centres[:-1], radius=0.05, shape=(140, 210), origin=(-3.5, -1.0))
    params = planner_params(inflation=0.22, proximity_cost=0.0, horizon_s=12.0, stuck_time=3.0,
                            stuck_inflation=0.4)
    planner = Planner(params, np.array([0.0, 8.0]))
    state = np.array([0.0, 3.0, math.pi / 2, 0.0])  # held in front of the gap
    through = planner.update(state, grid, 0.0)
    _, points = through.sample(0.05)
    assert _grid_distance(grid, points).min() < 0.4  # the narrow route
    for t in np.arange(0.1, 2.95, 0.1):
        planner.update(state, grid, float(t))
    assert planner.recoveries == 0
    detour = planner.update(state, grid, 3.0)
    assert planner.status.reason == "stuck" and planner.recoveries == 1
    _, points = detour.sample(0.05)
    assert _grid_distance(grid, points).min() > 0.35
    planner.update(state, grid, 10.0)
    assert planner.recoveries == 1  # once per episode
    planner.reset()
    assert planner.recoveries == 0
