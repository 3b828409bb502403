"""DWA baseline (Fox et al. 1997): window, rollouts, and reaching a goal through a few discs."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _control_helpers import DWA_PARAMS, JACKAL_BOUNDS, R_V, DiscField

from cbfsac_cli.control import unicycle
from cbfsac_cli.control.dwa import dwa_control, dynamic_window, rollouts, target_point

B = JACKAL_BOUNDS


def _drive(field: DiscField, x0: np.ndarray, goal: np.ndarray, seconds: float, path=None):
    """Closed loop on the ideal unicycle; returns (reached, min clearance d_o - r_v [m], recoveries)."""
    x, omega, min_clear, recoveries = x0.astype(float), 0.0, math.inf, 0
    for _ in range(int(seconds / DWA_PARAMS.dt)):
        if np.linalg.norm(x[:2] - goal) < DWA_PARAMS.goal_tolerance:
            return True, min_clear, recoveries
        u, info = dwa_control(x, omega, goal, field, DWA_PARAMS, B, path)
        recoveries += int(info.recovery)
        omega = float(u[1])
        for _ in range(5):
            a = unicycle.speed_limited_accel(x[3], u[0], DWA_PARAMS.dt / 5, B)
            x = unicycle.step(x, np.array([a, u[1]]), DWA_PARAMS.dt / 5)
            min_clear = min(min_clear, float(field.distance(x[None, :2])[0]) - R_V)
    return False, min_clear, recoveries


def test_reaches_the_goal_through_a_few_discs_without_touching_them() -> None:
    field = DiscField(np.array([[0.0, 3.0], [-1.5, 5.5], [1.2, 6.0], [0.2, 8.5]]), np.array([0.5, 0.4, 0.4, 0.5]))
    reached, min_clear, _ = _drive(field, np.array([0.0, 0.0, math.pi / 2, 0.0]), np.array([0.0, 11.0]), 30.0)
    assert reached and min_clear > 0.0


def test_follows_a_given_path_around_a_wall_of_discs() -> None:
    wall = np.column_stack([np.linspace(-3.0, 0.8, 12), np.full(12, 3.0)])  # open only to the right
    field = DiscField(wall, np.full(12, 0.25))
    corners = np.array([[0.0, 0.0], [0.0, 1.5], [1.8, 2.2], [1.8, 3.8], [0.0, 4.5], [0.0, 6.0]])
    legs = zip(corners[:-1], corners[1:], strict=True)
    path = np.concatenate([np.linspace(p, q, 10, endpoint=False) for p, q in legs])
    reached, min_clear, _ = _drive(field, np.array([0.0, 0.0, math.pi / 2, 0.0]), np.array([0.0, 6.0]), 30.0, path)
    assert reached and min_clear > 0.0


def test_dynamic_window_is_one_period_of_acceleration_inside_the_limits() -> None:
    vs, ws = dynamic_window(1.0, 0.0, DWA_PARAMS, B)
    assert vs[0] == pytest.approx(0.7) and vs[-1] == pytest.approx(1.3) and vs.size == DWA_PARAMS.v_samples
    assert ws[0] == pytest.approx(-0.6) and ws[-1] == pytest.approx(0.6)
    vs, ws = dynamic_window(0.0, 1.7, DWA_PARAMS, B)
    assert vs[0] == 0.0 and ws[-1] == pytest.approx(B.omega_max)


def test_rollouts_follow_exact_arcs() -> None:
    x = np.array([0.0, 0.0, 0.0, 0.0])
    points, theta_end = rollouts(x, np.array([1.0, 1.0]), np.array([0.0, 0.5]), DWA_PARAMS)
    np.testing.assert_allclose(points[0, -1], [2.0, 0.0], atol=1e-12)
    radius = 2.0  # v / omega
    np.testing.assert_allclose(points[1, -1], [radius * math.sin(1.0), radius * (1 - math.cos(1.0))], atol=1e-3)
    assert theta_end[1] == pytest.approx(1.0)


def test_brakes_and_flags_recovery_when_boxed_in() -> None:
    field = DiscField(np.array([[0.0, 0.6]]), np.array([0.2]))  # 0.07 m of clearance straight ahead
    u, info = dwa_control(np.array([0.0, 0.0, math.pi / 2, 1.5]), 0.0, np.array([0.0, 5.0]), field, DWA_PARAMS, B)
    assert info.recovery and u[0] == pytest.approx(B.a_min)


def test_target_point_looks_ahead_along_the_path() -> None:
    path = np.column_stack([np.zeros(11), np.linspace(0.0, 10.0, 11)])
    np.testing.assert_allclose(target_point(np.array([0.1, 2.0, 0.0, 0.0]), np.zeros(2), path, 1.5), [0.0, 4.0])
    np.testing.assert_allclose(target_point(np.zeros(4), np.array([3.0, 3.0]), None, 1.5), [3.0, 3.0])
