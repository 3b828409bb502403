"""Moving obstacles: reproducible streams, drawn speeds kept, clearances at the start, the region kept, errors."""

from __future__ import annotations

import dataclasses
import math
import zlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cbfsac_cli.geometry import barn
from cbfsac_cli.geometry.movers import (
    PROFILES,
    CircleMover,
    MoverField,
    MoverParams,
    SweepMover,
    WaypointMover,
    mover_region,
    mover_rng,
    plan_movers,
    route_x,
)

DURATION = 100.0  # s
TIMES = np.linspace(0.0, DURATION, 401)  # s
KEY = "test:0"


def corridor_grid() -> np.ndarray:
    """Side walls (rows 0 and 29) and a few cylinders across the field."""
    grid = np.zeros((30, 30), dtype=np.uint8)
    grid[[0, -1], :] = 1
    grid[8:11, 10:12] = 1
    grid[18, 22] = 1
    return grid


GEO = barn.world_geometry(corridor_grid())


def params(**over: object) -> MoverParams:
    """Recommended defaults with overrides."""
    base = dict(count=8, radius=0.075, speed_min=0.25, speed_max=1.0, profiles=PROFILES, start_clearance=1.5,
                goal_clearance=1.5, circle_radius_min=0.5, circle_radius_max=1.5, x_margin=0.35,
                region_start_margin=1.0, region_goal_margin=0.5, sweep_overhang=0.5, waypoint_leg_min=1.0)
    return MoverParams(**{**base, **over})


def field(seed: int = 0, key: str = KEY, **over: object) -> MoverField:
    return plan_movers(GEO, params(**over), mover_rng(seed, key), DURATION)


def test_same_seed_and_world_same_motion() -> None:
    a, b = field(7), field(7)
    assert a == b
    for t in (0.0, 0.37, 12.5, 64.0, DURATION):
        np.testing.assert_array_equal(a.positions(t), b.positions(t))
        np.testing.assert_array_equal(a.velocities(t), b.velocities(t))


def test_other_seed_or_world_other_motion() -> None:
    base = field(7).positions(5.0)
    assert not np.allclose(base, field(8).positions(5.0))
    assert not np.allclose(base, field(7, key="test:1").positions(5.0))


def test_stream_is_its_own() -> None:
    """Not the plain generator of the same seed, and not shifted by the world key alone."""
    draws = mover_rng(3, KEY).random(4)
    assert not np.allclose(draws, np.random.default_rng(3).random(4))
    assert not np.allclose(draws, np.random.default_rng(np.random.SeedSequence(3)).random(4))
    untagged = np.random.SeedSequence([3, zlib.crc32(KEY.encode())])  # what another (seed, world) stream might use
    assert not np.allclose(draws, np.random.default_rng(untagged).random(4))
    np.testing.assert_array_equal(draws, mover_rng(3, KEY).random(4))


def test_every_profile_is_drawn() -> None:
    kinds = {m.profile for s in range(10) for m in field(s).movers}
    assert kinds == set(PROFILES)
    assert {m.profile for m in field(0, profiles=("circle",)).movers} == {"circle"}


@pytest.mark.parametrize("profile", PROFILES)
def test_speeds_drawn_and_kept(profile: str) -> None:
    """Speeds in range; the finite-difference speed never exceeds the drawn one and equals it away from the
    turning points (sweep ends, waypoint corners); the analytic velocity matches the finite difference there."""
    lo, hi, dt = 0.3, 1.6, 1e-4
    for seed in range(4):
        f = field(seed, profiles=(profile,), speed_min=lo, speed_max=hi)
        ts = np.random.default_rng(seed).uniform(dt, 0.9 * DURATION, 200)
        for i, m in enumerate(f.movers):
            assert m.profile == profile and lo <= m.speed <= hi
            fd = np.array([(f.positions(t + dt)[i] - f.positions(t - dt)[i]) / (2 * dt) for t in ts])
            measured = np.linalg.norm(fd, axis=1)
            assert np.all(measured <= m.speed * (1 + 1e-6) + 1e-9)
            steady = np.isclose(measured, m.speed, rtol=1e-6)
            assert steady.mean() > 0.9, (profile, m.speed, measured)
            vel = np.array([f.velocities(t)[i] for t in ts])
            np.testing.assert_allclose(vel[steady], fd[steady], rtol=1e-5, atol=1e-6)


def test_field_matches_single_movers() -> None:
    f = field(11)
    for t in (0.0, 3.3, 77.7, DURATION + 50.0):
        np.testing.assert_allclose(f.positions(t), np.array([m.position(t) for m in f.movers]))
        np.testing.assert_allclose(f.velocities(t), np.array([m.velocity(t) for m in f.movers]))


@settings(max_examples=60)
@given(seed=st.integers(0, 2**63 - 1), profile=st.sampled_from([*[(p,) for p in PROFILES], PROFILES]),
       start_c=st.floats(0.6, 3.0), goal_c=st.floats(1.0, 3.0))
def test_no_mover_starts_near_start_or_goal(seed: int, profile: tuple[str, ...], start_c: float,
                                            goal_c: float) -> None:
    f = plan_movers(GEO, params(profiles=profile, start_clearance=start_c, goal_clearance=goal_c),
                    mover_rng(seed, KEY), DURATION)
    p0 = f.positions(0.0)
    assert p0.shape == (8, 2)
    assert np.all(np.linalg.norm(p0 - GEO.start[:2], axis=1) >= start_c)
    assert np.all(np.linalg.norm(p0 - GEO.goal, axis=1) >= goal_c)


@settings(max_examples=25)
@given(seed=st.integers(0, 2**31 - 1))
def test_positions_stay_in_region(seed: int) -> None:
    f = field(seed, speed_max=2.0)
    x0, y0, x1, y1 = mover_region(GEO, params())
    # inside the side walls' inner faces (x = -4.35, -0.15) with the body, past the start, short of the goal
    assert x0 - 0.075 > -4.35 and x1 + 0.075 < -0.15 and y0 > GEO.start[1] and y1 < GEO.goal[1]
    pts = np.array([f.positions(t) for t in TIMES])  # (T, K, 2)
    eps = 1e-9
    assert np.all((pts[..., 0] >= x0 - eps) & (pts[..., 0] <= x1 + eps))
    assert np.all((pts[..., 1] >= y0 - eps) & (pts[..., 1] <= y1 + eps))


def test_sweeps_cross_the_route() -> None:
    sweeps = [m for s in range(5) for m in field(s, profiles=("sweep",)).movers]
    for m in sweeps:
        assert isinstance(m, SweepMover)
        rx = route_x(GEO, m.y)
        assert m.x_a <= rx - 0.5 and m.x_b >= rx + 0.5
        xs = np.array([m.position(t)[0] for t in np.linspace(0, 2 * (m.x_b - m.x_a) / m.speed, 200)])
        assert xs.min() < rx < xs.max()


def test_circles_keep_their_radius_and_waypoints_cover_the_episode() -> None:
    for m in field(2, profiles=("circle",)).movers:
        assert isinstance(m, CircleMover)
        d = [math.dist(m.position(t), (m.cx, m.cy)) for t in TIMES]
        np.testing.assert_allclose(d, m.r)
        assert 0.5 <= m.r <= 1.5
    for m in field(2, profiles=("waypoints",)).movers:
        assert isinstance(m, WaypointMover)
        legs = np.linalg.norm(np.diff(np.asarray(m.waypoints), axis=0), axis=1)
        assert legs.sum() >= m.speed * DURATION and legs.min() >= 1.0
        assert np.linalg.norm(m.velocity(DURATION * 0.99)) == pytest.approx(m.speed)
        np.testing.assert_allclose(m.position(DURATION * 10), m.waypoints[-1])  # then holds
        np.testing.assert_array_equal(m.velocity(DURATION * 10), [0.0, 0.0])


def test_count_zero_and_still_movers() -> None:
    empty = field(1, count=0)
    assert empty.movers == () and empty.positions(3.0).shape == (0, 2) and empty.velocities(3.0).shape == (0, 2)
    still = field(1, speed_min=0.0, speed_max=0.0)
    np.testing.assert_array_equal(still.positions(0.0), still.positions(50.0))
    assert np.all(still.velocities(10.0) == 0.0)


@pytest.mark.parametrize(
    ("over", "message"),
    [
        ({"count": -1}, "count must be a whole number >= 0"),
        ({"count": 2.5}, "count must be a whole number"),
        ({"speed_min": -0.1}, "0 <= speed_min <= speed_max"),
        ({"speed_min": 1.5, "speed_max": 1.0}, "0 <= speed_min <= speed_max"),
        ({"speed_max": float("nan")}, "speed_min <= speed_max"),
        ({"radius": 0.0}, "radius must be > 0 m"),
        ({"circle_radius_min": -1.0}, "circle_radius_min must be > 0 m"),
        ({"circle_radius_min": 2.0, "circle_radius_max": 1.0}, "exceeds circle_radius_max"),
        ({"start_clearance": -0.5}, "start_clearance must be >= 0 m"),
        ({"profiles": ()}, "non-empty selection"),
        ({"profiles": ("sweep", "zigzag")}, "non-empty selection"),
    ],
)
def test_params_validation(over: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        params(**over)


def test_impossible_plans_fail_clearly() -> None:
    rng = mover_rng(0, KEY)
    with pytest.raises(ValueError, match="no .* start clear of start_clearance"):
        plan_movers(GEO, params(start_clearance=50.0), rng, DURATION)
    with pytest.raises(ValueError, match="does not fit the region"):
        plan_movers(GEO, params(circle_radius_min=2.5, circle_radius_max=3.0), rng, DURATION)
    with pytest.raises(ValueError, match="region .* is empty"):
        plan_movers(GEO, params(region_start_margin=6.0, region_goal_margin=5.0), rng, DURATION)
    with pytest.raises(ValueError, match="sweep_overhang"):
        plan_movers(GEO, params(sweep_overhang=3.0), rng, DURATION)
    with pytest.raises(ValueError, match="duration"):
        plan_movers(GEO, params(), rng, -1.0)
    # a profile that is not drawn is not checked
    assert len(plan_movers(GEO, params(profiles=("circle",), sweep_overhang=3.0), rng, DURATION).movers) == 8


def test_frozen_and_replace() -> None:
    p = params()
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.count = 3  # type: ignore[misc]
    with pytest.raises(ValueError, match="radius"):
        dataclasses.replace(p, radius=-1.0)
