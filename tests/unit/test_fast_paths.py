"""The per-cycle fast paths give the same values as the straightforward computations they replaced.

Trajectory scalar queries vs the scipy spline, Esdf.sample vs Esdf.distance and its own finite differences,
FootprintClearance's wall pruning vs every wall, coarsen vs a block reduction,
the planner's search-grid cache vs a fresh build, and the float angle wrap vs numpy's.
"""

from __future__ import annotations

import math

import numpy as np
from _control_helpers import planner_params
from _geometry_helpers import open_world
from hypothesis import given, settings
from hypothesis import strategies as st

from cbfsac_cli.geometry.angles import wrap_angle, wrap_angle_float
from cbfsac_cli.geometry.clearance import FootprintClearance, polygon_distance, rectangle_to_circles
from cbfsac_cli.geometry.esdf import esdf_from_occupied
from cbfsac_cli.planning.planner import GridView, Planner
from cbfsac_cli.planning.search import build_search_grid, coarsen
from cbfsac_cli.planning.trajectory import Trajectory

RES = 0.05


def _random_trajectory(rng: np.random.Generator, clamped: bool) -> Trajectory:
    m = int(rng.integers(2, 60))
    times = np.cumsum(np.r_[0.0, rng.uniform(0.02, 0.1, m - 1)])
    positions = np.cumsum(rng.normal(0.0, 0.1, (m, 2)), axis=0)
    ends = (rng.normal(0.0, 1.0, 2), rng.normal(0.0, 1.0, 2)) if clamped else (None, None)
    return Trajectory(float(rng.uniform(0.0, 20.0)), times, positions, rng.uniform(-3.0, 3.0, m), *ends)


def test_trajectory_scalar_queries_equal_the_scipy_spline_bit_for_bit() -> None:
    rng = np.random.default_rng(3)
    for k in range(40):
        traj = _random_trajectory(rng, clamped=bool(k % 2))
        spline, d1, d2 = traj._spline, traj._d1, traj._d2  # what the queries called before
        times = np.r_[traj.t0 + traj.times, traj.t0 + rng.uniform(-0.3, traj.duration + 0.3, 50)]
        for t in times.tolist():
            tau = min(max(t - traj.t0, 0.0), traj.duration)
            inside = 0.0 <= t - traj.t0 <= traj.duration
            assert np.array_equal(traj.position(t), spline(tau))
            assert np.array_equal(traj.velocity(t), d1(tau) if inside else np.zeros(2))
            assert np.array_equal(traj.acceleration(t), d2(tau) if inside else np.zeros(2))
            vel = d1(tau)
            if math.hypot(vel[0], vel[1]) > 1e-2:
                assert traj.theta_r(t) == math.atan2(vel[1], vel[0])


def test_trajectory_kinematics_equal_the_scalar_queries() -> None:
    rng = np.random.default_rng(4)
    for k in range(40):
        traj = _random_trajectory(rng, clamped=bool(k % 2))
        times = np.r_[traj.t0 + traj.times, traj.t0 + rng.uniform(-0.3, traj.duration + 0.3, 50)]
        pos, vel, acc, theta, omega = traj.kinematics(times)
        for i, t in enumerate(times.tolist()):
            assert np.array_equal(pos[i], traj.position(t))
            assert np.array_equal(vel[i], traj.velocity(t))
            assert np.array_equal(acc[i], traj.acceleration(t))
            assert math.isclose(theta[i], traj.theta_r(t), rel_tol=1e-15, abs_tol=1e-15)
            assert math.isclose(omega[i], traj.omega_r(t), rel_tol=1e-12, abs_tol=1e-12)


def test_esdf_sample_agrees_with_distance_and_its_derivatives() -> None:
    rng = np.random.default_rng(5)
    field = esdf_from_occupied(rng.random((40, 30)) < 0.05, np.array([-1.0, 2.0]), RES, 2.0)
    points = np.array([-1.0, 2.0]) + rng.uniform(0.1, 0.9, (200, 2)) * [2.0, 1.5]  # inside the window
    dist = field.distance(points)
    eps = 1e-6
    for (x, y), d in zip(points, dist, strict=True):
        s = field.sample(x, y)
        assert math.isclose(s.d, d, rel_tol=1e-12, abs_tol=1e-12)  # the same interpolant
        numeric = (field.distance(np.array([[x + eps, y], [x, y + eps]])) - d) / eps
        np.testing.assert_allclose(s.grad, numeric, atol=1e-3)


def _all_walls_clearance(pose: tuple[float, float, float], geometry, length: float, width: float) -> float:
    c, s = math.cos(pose[2]), math.sin(pose[2])
    axis, normal = np.array([c, s]), np.array([-s, c])
    signs = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], dtype=float)
    robot = np.array(pose[:2]) + signs[:, :1] * length / 2 * axis + signs[:, 1:] * width / 2 * normal
    best = float(rectangle_to_circles(pose, length, width, geometry.cylinders, geometry.cylinder_radius).min())
    for p0, p1 in geometry.walls:
        along = (p1 - p0) / np.linalg.norm(p1 - p0)
        across = np.array([-along[1], along[0]]) * geometry.wall_thickness / 2
        box = np.array([p1 + across, p0 + across, p0 - across, p1 - across])
        best = min(best, polygon_distance(robot, box))
    return best


def test_footprint_clearance_wall_pruning_changes_nothing() -> None:
    walls = [[[-3.0, -2.0], [-3.0, 12.0]], [[3.0, -2.0], [3.0, 12.0]], [[-3.0, -2.0], [3.0, -2.0]]]
    rng = np.random.default_rng(11)
    geometry = open_world(rng.uniform([-2.8, -1.8], [2.8, 11.8], (60, 2)), walls)
    clearance = FootprintClearance(0.5, 0.4, geometry)
    for _ in range(400):
        pose = (float(rng.uniform(-3.3, 3.3)), float(rng.uniform(-2.3, 12.0)), float(rng.uniform(-4.0, 4.0)))
        assert math.isclose(clearance(pose), _all_walls_clearance(pose, geometry, 0.5, 0.4), abs_tol=1e-12)


def test_coarsen_equals_a_block_any() -> None:
    rng = np.random.default_rng(13)
    for _ in range(200):
        shape, factor = tuple(int(n) for n in rng.integers(1, 40, 2)), int(rng.integers(1, 5))
        occupied = rng.random(shape) < 0.2
        px, py = -shape[0] % factor, -shape[1] % factor
        padded = np.pad(occupied, ((0, px), (0, py)))
        blocks = padded.reshape(padded.shape[0] // factor, factor, padded.shape[1] // factor, factor)
        assert np.array_equal(coarsen(occupied, factor), blocks.any(axis=(1, 3)))


def test_planner_search_grid_cache_matches_a_fresh_build() -> None:
    params = planner_params()
    planner = Planner(params, np.array([0.0, 13.0]))
    rng = np.random.default_rng(17)
    occupied = rng.random((120, 240)) < 0.01
    origin = np.array([-3.0, -1.0])
    for step in range(4):
        if step == 2:
            occupied = occupied.copy()
            occupied[60, 100] = True
        grid = GridView(occupied, origin, RES)
        got = planner._search_grid(grid)
        ref = build_search_grid(occupied, origin, RES, params.search_resolution, params.inflation,
                                params.proximity_cost, params.proximity_band)
        for name in ("blocked", "cost", "clearance", "origin"):
            assert np.array_equal(getattr(got, name), getattr(ref, name))
        assert got.resolution == ref.resolution


def test_esdf_samples_equal_sample_point_by_point() -> None:
    rng = np.random.default_rng(11)
    field = esdf_from_occupied(rng.random((40, 30)) < 0.05, np.array([-1.0, 2.0]), RES, 2.0)
    points = np.array([-1.0, 2.0]) + rng.uniform(-0.2, 1.1, (300, 2)) * [2.0, 1.5]  # inside and past the edges
    d, grad, hess = field.samples(points)
    for k, (x, y) in enumerate(points):
        s = field.sample(x, y)
        assert math.isclose(d[k], s.d, rel_tol=1e-12, abs_tol=1e-12)
        np.testing.assert_allclose(grad[k], s.grad, rtol=1e-12, atol=1e-10)
        np.testing.assert_allclose(hess[k], s.hess, rtol=1e-12, atol=1e-8)


@settings(max_examples=500, deadline=None)
@given(st.floats(min_value=-1e6, max_value=1e6, allow_nan=False))
def test_the_float_angle_wrap_equals_the_numpy_wrap_bit_for_bit(theta: float) -> None:
    assert wrap_angle_float(theta) == float(wrap_angle(theta))
    assert math.copysign(1.0, wrap_angle_float(theta)) == math.copysign(1.0, float(wrap_angle(theta)))
