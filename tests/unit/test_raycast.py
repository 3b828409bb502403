"""Exact LiDAR ray casting (geometry/raycast.py) and footprint clearance (geometry/clearance.py)."""

from __future__ import annotations

import math

import numpy as np
from _geometry_helpers import open_world
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from cbfsac_cli.geometry.clearance import (
    _box_corners,
    footprint_clearance,
    polygon_distance,
    rectangle_box_distance,
    rectangle_to_circles,
)
from cbfsac_cli.geometry.raycast import beam_angles, cast_boxes, cast_circles, cast_world


def test_beam_angles_span_the_field_of_view() -> None:
    a = beam_angles(270.0, 720)
    assert a.shape == (720,)
    assert math.isclose(a[0], -3 * math.pi / 4) and math.isclose(a[-1], 3 * math.pi / 4)


def test_beam_through_cylinder_centre_reads_distance_minus_radius() -> None:
    r = cast_circles(np.zeros(2), np.array([0.0, math.pi / 2, math.pi]), np.array([[2.0, 0.0]]), 0.075, 30.0)
    assert math.isclose(r[0], 2.0 - 0.075, abs_tol=1e-12)
    assert np.isinf(r[1]) and np.isinf(r[2])


def test_offset_beam_matches_chord_formula() -> None:
    # Circle at (3, 0.05): the horizontal beam y = 0 enters at x = 3 - sqrt(r^2 - 0.05^2).
    r = cast_circles(np.zeros(2), np.array([0.0]), np.array([[3.0, 0.05]]), 0.075, 30.0)
    assert math.isclose(r[0], 3.0 - math.sqrt(0.075**2 - 0.05**2), abs_tol=1e-12)


def test_nearer_circle_occludes_farther_one_and_range_limit_applies() -> None:
    centres = np.array([[5.0, 0.0], [2.0, 0.0], [40.0, 0.0]])
    assert math.isclose(cast_circles(np.zeros(2), np.array([0.0]), centres, 0.075, 30.0)[0], 1.925)
    assert np.isinf(cast_circles(np.zeros(2), np.array([0.0]), centres[2:], 0.075, 30.0)[0])


def test_beams_across_the_angle_wrap_hit() -> None:
    # A circle straight behind (angle pi) seen by beams at -pi + eps and pi - eps.
    a = np.array([math.pi - 1e-3, -math.pi + 1e-3])
    r = cast_circles(np.zeros(2), a, np.array([[-1.0, 0.0]]), 0.075, 30.0)
    assert np.all(np.abs(r - 0.925) < 1e-3)


def test_beam_from_inside_a_circle_reads_zero() -> None:
    r = cast_circles(np.array([1.0, 0.01]), np.array([0.3]), np.array([[1.0, 0.0]]), 0.075, 30.0)
    assert r[0] == 0.0


@settings(max_examples=60, deadline=None)
@given(cx=st.floats(-5, 5), cy=st.floats(-5, 5), angle=st.floats(-math.pi, math.pi))
def test_circle_hits_agree_with_brute_force_marching(cx: float, cy: float, angle: float) -> None:
    direction = np.array([math.cos(angle), math.sin(angle)])
    assume(abs(abs(cx * direction[1] - cy * direction[0]) - 0.3) > 1e-3)  # not tangent
    assume(math.hypot(cx, cy) > 0.31)  # origin outside
    r = cast_circles(np.zeros(2), np.array([angle]), np.array([[cx, cy]]), 0.3, 30.0)[0]
    s = np.linspace(0.0, 15.0, 150001)  # 0.1 mm steps
    inside = np.hypot(s * direction[0] - cx, s * direction[1] - cy) <= 0.3
    if inside.any():
        assert abs(r - s[np.argmax(inside)]) < 2e-4
    else:
        assert np.isinf(r)


def test_wall_box_ranges_front_face_and_side() -> None:
    wall = np.array([[[-1.0, 2.0], [1.0, 2.0]]])  # horizontal wall at y = 2, 0.2 m thick
    a = np.array([math.pi / 2, math.atan2(2.0, 0.5), 0.0])
    r = cast_boxes(np.zeros(2), a, wall, 0.2, 30.0)
    assert math.isclose(r[0], 1.9, abs_tol=1e-12)
    assert math.isclose(r[1], 1.9 / math.sin(a[1]), abs_tol=1e-12)
    assert np.isinf(r[2])


def test_world_cast_takes_the_nearest_obstacle() -> None:
    # A wall at x = 2 (0.15 m thick) in front of a cylinder at x = 3: the wall's near face wins.
    world = open_world([[3.0, 0.0], [0.0, 1.0]], walls=[[[2.0, -1.0], [2.0, 1.0]]])
    r = cast_world(np.zeros(2), np.array([0.0, 0.4, math.pi / 2]), world, 30.0)
    assert math.isclose(r[0], 2.0 - 0.075, abs_tol=1e-12)
    assert math.isclose(r[1], (2.0 - 0.075) / math.cos(0.4), abs_tol=1e-12)
    assert math.isclose(r[2], 1.0 - 0.075, abs_tol=1e-12)


def test_rectangle_to_circle_clearance_analytic() -> None:
    # Robot 0.5 x 0.4 at origin facing +x: circle of r 0.1 at (0.45, 0) -> gap 0.45 - 0.25 - 0.1.
    d = rectangle_to_circles((0.0, 0.0, 0.0), 0.5, 0.4, np.array([[0.45, 0.0], [0.0, 0.0]]), 0.1)
    assert math.isclose(d[0], 0.1, abs_tol=1e-12)
    assert math.isclose(d[1], -0.2 - 0.1, abs_tol=1e-12)
    # Facing +y, the same circle is beside the robot: gap 0.45 - 0.2 - 0.1.
    d = rectangle_to_circles((0.0, 0.0, math.pi / 2), 0.5, 0.4, np.array([[0.45, 0.0]]), 0.1)
    assert math.isclose(d[0], 0.15, abs_tol=1e-12)
    # Corner: circle diagonally off the corner (0.25, 0.2).
    d = rectangle_to_circles((0.0, 0.0, 0.0), 0.5, 0.4, np.array([[0.55, 0.6]]), 0.1)
    assert math.isclose(d[0], 0.5 - 0.1, abs_tol=1e-12)


def test_polygon_distance_separated_and_overlapping() -> None:
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=float)
    assert math.isclose(polygon_distance(square, square + [3.0, 0.0]), 2.0)
    assert math.isclose(polygon_distance(square, square + [3.0, 4.0]), math.hypot(2.0, 3.0))  # corner-corner
    assert math.isclose(polygon_distance(square, square + [0.75, 0.0]), -0.25)


def test_footprint_clearance_takes_walls_and_cylinders() -> None:
    world = open_world([[1.0, 0.0]], walls=[[[-2.0, 0.6], [2.0, 0.6]]])
    # Wall box spans y in [0.525, 0.675]; robot half-width 0.2 -> gap 0.325; cylinder gap 1 - 0.25 - 0.075.
    assert math.isclose(footprint_clearance((0.0, 0.0, 0.0), 0.5, 0.4, world), 0.325, abs_tol=1e-12)
    assert math.isclose(footprint_clearance((0.5, 0.0, 0.0), 0.5, 0.4, world), 0.175, abs_tol=1e-12)


@settings(max_examples=200, deadline=None)
@given(x=st.floats(-1.5, 1.5), y=st.floats(-1.5, 1.5), theta=st.floats(-math.pi, math.pi),
       wall_angle=st.floats(-math.pi, math.pi), wall_len=st.floats(0.2, 3.0), thickness=st.floats(0.05, 0.4))
def test_rectangle_box_distance_equals_the_general_polygon_distance(x: float, y: float, theta: float,
                                                                    wall_angle: float, wall_len: float,
                                                                    thickness: float) -> None:
    axis = np.array([[math.cos(wall_angle), math.sin(wall_angle)]])
    half = np.array([[wall_len / 2.0, thickness / 2.0]])
    centre = np.array([[0.1, -0.2]])
    fast = rectangle_box_distance((x, y, theta), 0.508, 0.43, (*centre[0], *axis[0], *half[0]))
    robot = _box_corners(np.array([x, y]), np.array([math.cos(theta), math.sin(theta)]), np.array([0.254, 0.215]))
    box = _box_corners(centre[0], axis[0], half[0])
    assert math.isclose(fast, polygon_distance(robot, box), abs_tol=1e-12)
