"""The deadlock manoeuvre (control.unstick) and its wrapper around the trackers (control.trackers.UnstickWrapper)."""

from __future__ import annotations

import math

import numpy as np
from _control_helpers import DiscField, WallField
from hypothesis import given, settings
from hypothesis import strategies as st

from cbfsac_cli.config import load_config
from cbfsac_cli.control import unicycle
from cbfsac_cli.control.interface import Perception
from cbfsac_cli.control.trackers import UnstickWrapper
from cbfsac_cli.control.unicycle import arcs
from cbfsac_cli.control.unstick import H_TOLERANCE, UnstickParams, choose, creep, retrace, route_target
from cbfsac_cli.planning.trajectory import Trajectory
from cbfsac_cli.runtime.params import barrier, make_controller

DT = 0.1
#: The manoeuvres' settings these tests were written for (today configs/default.toml's [unstick] values).
PARAMS = UnstickParams(after_s=2.0, rest_speed=0.05, creep=True, speed=0.25, turn_rate=1.0, duration_s=1.0,
                       turn_s=2.0, lookahead=1.0, retrace_m=1.0)
#: A wall above, y >= 2 (d_o = 2 - y).
WALL = WallField(np.array([0.0, -1.0]), -2.0)


def _h_of(field):
    b = barrier(load_config())
    return lambda states: b.linearise(states, field)[0]


def _nosed_in(heading: float) -> np.ndarray:
    """At rest below WALL, heading [rad] toward it, the capsule's front end on the barrier's boundary (h = 0)."""
    b = barrier(load_config())
    lo, hi = 0.0, 2.0  # bisect the distance of the centre from the wall
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        x = np.array([0.0, 2.0 - mid, heading, 0.0])
        lo, hi = (lo, mid) if b.linearise(x[None], WALL)[0][0] > 0.0 else (mid, hi)
    return np.array([0.0, 2.0 - hi, heading, 0.0])


@settings(max_examples=60, deadline=None)
@given(v=st.floats(-0.5, 0.5), w=st.floats(-1.5, 1.5), theta=st.floats(-math.pi, math.pi))
def test_rollout_is_the_unicycle_held_at_v_and_omega(v: float, w: float, theta: float) -> None:
    """Exact arcs: the same poses as integrating the unicycle finely with the speed held."""
    x = np.array([0.3, -0.2, theta, v])
    poses = arcs(x, v, w, 10, DT)
    fine = x.copy()
    for _ in range(100):
        fine = unicycle.step(fine, np.array([0.0, w]), DT / 10)
    np.testing.assert_allclose(poses[-1, :2], fine[:2], atol=1e-6)
    assert math.isclose(poses[-1, 2], theta + w * 1.0, abs_tol=1e-9) and np.all(poses[:, 3] == v)


def test_route_target_walks_the_lookahead_along_the_route_from_the_nearest_point() -> None:
    route = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 2.0]])
    np.testing.assert_allclose(route_target(route, np.array([0.1, 0.3]), 1.5), [1.0, 0.5])
    np.testing.assert_allclose(route_target(route, np.array([0.9, -0.1]), 0.5), [1.0, 0.5])
    np.testing.assert_allclose(route_target(route, np.array([0.0, 0.0]), 10.0), [1.0, 2.0])  # the route's end


def test_nosed_into_a_wall_it_backs_out_then_turns_to_the_route_and_h_never_falls() -> None:
    """The deadlock the sweeps traced: at rest with the capsule's nose on the boundary, the route off to the
    left along the wall. Turning there in place swings the nose into the wall (the short way passes through
    the wall's normal), so a filter holds the robot still; the manoeuvre backs away first, then turns."""
    x = _nosed_in(math.radians(60.0))
    h_of = _h_of(WALL)
    h_now = float(h_of(x[None])[0])
    target = np.array([-5.0, x[1]])
    turned = arcs(x, 0.0, 1.0, 12, DT)  # the short way toward the target, in place
    assert h_of(turned).min() < -0.01  # blocked: why the tracker is stuck
    m = choose(x, h_now, target, h_of, PARAMS, DT)
    assert m is not None and m.commands[0, 0] < 0.0  # backs up first
    assert m.error < 0.1  # and ends facing the target
    states, pose = [], np.array([x[0], x[1], x[2], 0.0])
    for v, w in m.commands:
        pose = arcs(pose, v, w, 1, DT)[0]
        states.append(pose)
    assert h_of(np.array(states)).min() >= min(h_now, 0.0) - H_TOLERANCE


def test_wedged_where_every_motion_lowers_h_it_stays() -> None:
    """A corridor exactly as wide as the capsule: every turn swings an end into a wall and the route lies
    behind, so no manoeuvre is admissible and none is offered (the barrier keeps the robot where it is)."""
    b = barrier(load_config())
    half = b.r_v  # walls at y = +-r_v: h = 0 with the capsule along the corridor

    class Corridor:
        def sample(self, px: float, py: float):
            return (WallField(np.array([0.0, -1.0]), -half) if py > 0 else
                    WallField(np.array([0.0, 1.0]), -half)).sample(px, py)

    x = np.array([0.0, 0.0, 0.0, 0.0])
    h_of = _h_of(Corridor())
    assert choose(x, float(h_of(x[None])[0]), np.array([-3.0, 0.0]), h_of, PARAMS, DT) is None


def _perception(x: np.ndarray) -> Perception:
    cfg = load_config()
    sample = WALL.sample(float(x[0]), float(x[1]))
    h, lf, lg = barrier(cfg).evaluate(x, WALL, sample)
    t = np.linspace(0.0, 5.0, 101)
    route = Trajectory.from_samples(0.0, t, np.column_stack([x[0] - t, np.full_like(t, x[1])]))
    return Perception(x=x, field=WALL, d_o=sample.d, grad=sample.grad, h=h, lf=lf, lg=lg, traj=route, t=0.0,
                      goal=np.array([-5.0, x[1]]))


def test_the_wrapped_pd_manoeuvres_only_after_being_held_at_rest_for_after_s_and_only_then_reverses() -> None:
    cfg = load_config()
    controller = make_controller("pd", cfg)
    assert isinstance(controller, UnstickWrapper)
    p = _perception(_nosed_in(math.radians(60.0)))
    held = int(round(cfg.unstick.after_s / cfg.rates.control_dt))
    pushing = np.array([3.0, 1.8])  # the tracker asks to drive and turn into the wall
    for _ in range(held - 1):
        step = controller.act(p, pushing, 1.0)
        assert step.v_floor is None and step.u[0] <= 1e-9  # held: the barrier's step, forward only
    step = controller.act(p, pushing, 1.0)
    assert step.v_floor == -cfg.unstick.speed and step.u[0] < 0.0 and step.intervened  # backing out
    assert controller.diagnostics() == {"unstick_manoeuvres": 1, "unstick_creeps": 0, "unstick_retraces": 0}
    controller.reset()
    for _ in range(2 * held):
        assert controller.act(p, pushing, None).v_floor is None  # no ZCBF: nothing holds it, no manoeuvre


def test_disabled_in_config_the_trackers_are_bare() -> None:
    cfg = load_config(overrides=["unstick.enabled=false"])
    assert not isinstance(make_controller("pd", cfg), UnstickWrapper)
    assert not isinstance(make_controller("mpc", cfg), UnstickWrapper)


def _below_wall(heading: float, h_target: float) -> np.ndarray:
    """At rest below WALL with heading [rad] and h = h_target [m] (bisected on the centre's distance)."""
    b = barrier(load_config())
    lo, hi = 0.0, 3.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        x = np.array([0.0, 2.0 - mid, heading, 0.0])
        lo, hi = (mid, hi) if b.linearise(x[None], WALL)[0][0] < h_target else (lo, mid)
    return np.array([0.0, 2.0 - hi, heading, 0.0])


def test_a_stalled_robot_creeps_along_the_route_and_h_never_falls_below_zero() -> None:
    """A stall: at rest beside a wall (h = 0.05 m), the route straight ahead. The creep drives forward for the
    whole duration at walking pace, h never below 0."""
    h_of = _h_of(WALL)
    x = _below_wall(math.pi, 0.05)
    m = creep(x, float(h_of(x[None])[0]), np.array([-5.0, x[1]]), h_of, PARAMS, DT)
    assert m is not None and m.commands.shape == (int(round(PARAMS.duration_s / DT)), 2)
    assert np.all(m.commands[:, 0] == PARAMS.speed) and m.error < 0.05
    states = arcs(x, PARAMS.speed, float(m.commands[0, 1]), m.commands.shape[0], DT)
    assert h_of(states).min() >= -H_TOLERANCE


def test_the_creep_stops_before_h_would_cross_zero_and_is_refused_where_it_cannot_advance() -> None:
    h_of = _h_of(WALL)
    # facing the wall, 0.2 m of h left, the route through it (at 0.1 m the first step is refused: the shipped
    # barrier budgets robot.latency_s of reaction at creep speed)
    toward = _below_wall(math.pi / 2, 0.2)
    m = creep(toward, 0.2, np.array([0.0, 5.0]), h_of, PARAMS, DT)
    assert m is not None and 0 < m.commands.shape[0] < int(round(PARAMS.duration_s / DT))
    states = arcs(toward, PARAMS.speed, 0.0, m.commands.shape[0], DT)
    assert h_of(states).min() >= -H_TOLERANCE
    nosed = _nosed_in(math.pi / 2)  # h = 0 already: no step forward is admissible
    assert creep(nosed, float(h_of(nosed[None])[0]), np.array([0.0, 5.0]), h_of, PARAMS, DT) is None


def test_the_wrapped_tracker_creeps_out_of_a_stall_only_with_unstick_creep() -> None:
    """At rest with the tracker asking for nothing (the MPC's plan held still by its own rows): after twice
    after_s, a creep forward along the route; with unstick.creep = false the robot stays."""
    p = _perception(_below_wall(math.pi, 0.05))
    still = np.zeros(2)
    for overrides, creeps in (([], 1), (["unstick.creep=false"], 0)):
        cfg = load_config(overrides=overrides)
        controller = make_controller("pd", cfg)
        held = 2 * int(round(cfg.unstick.after_s / cfg.rates.control_dt))
        steps = [controller.act(p, still, 1.0) for _ in range(held)]
        assert all(abs(s.u[0]) <= 1e-9 for s in steps[:-1])
        assert (steps[-1].u[0] > 0.0) == bool(creeps)  # the creep's first command accelerates forward
        assert controller.diagnostics() == {"unstick_manoeuvres": creeps, "unstick_creeps": creeps,
                                            "unstick_retraces": 0}


def _arc_trail(radius: float, length: float, spacing: float = 0.02) -> tuple[np.ndarray, np.ndarray]:
    """The trail (n, 2) of a robot that drove forward from the origin, heading east, on a left arc of `radius`
    [m] for `length` [m], and its pose at the end [x, y, theta, 0] (at rest, facing along the arc)."""
    phi = np.arange(0.0, length + 1e-9, spacing) / radius
    trail = np.column_stack([radius * np.sin(phi), radius * (1.0 - np.cos(phi))])
    return trail, np.array([trail[-1, 0], trail[-1, 1], phi[-1], 0.0])


def _drive(x: np.ndarray, commands: np.ndarray) -> np.ndarray:
    """The states (n, 4) the commands (n, 2) reach from x, one control period each."""
    states, pose = [], np.array([x[0], x[1], x[2], 0.0])
    for v, w in commands:
        pose = arcs(pose, v, w, 1, DT)[0]
        states.append(pose)
    return np.array(states)


@settings(max_examples=25, deadline=None)
@given(radius=st.floats(0.5, 3.0), length=st.floats(0.3, 2.0))
def test_the_retrace_backs_along_the_trail_it_came_in_by(radius: float, length: float) -> None:
    """Backing along a curved trail: every state within 3 cm of the trail, facing along it (the body sweeps the
    ground it swept coming in), for min(retrace_m, the trail's length)."""
    trail, x = _arc_trail(radius, length)
    commands, states = retrace(x, trail, PARAMS, DT)
    retraced = commands.shape[0] * PARAMS.speed * DT
    assert np.all(commands[:, 0] == -PARAMS.speed) and np.all(np.abs(commands[:, 1]) <= PARAMS.turn_rate)
    trail_length = float(np.linalg.norm(np.diff(trail, axis=0), axis=1).sum())
    assert min(PARAMS.retrace_m, trail_length) - PARAMS.speed * DT - 1e-9 <= retraced <= trail_length + 1e-9
    np.testing.assert_allclose(_drive(x, commands), states, atol=1e-9)
    gap = np.min(np.linalg.norm(states[:, None, :2] - trail[None], axis=2), axis=1)
    assert gap.max() < 0.03
    tangent = np.arctan2(states[:, 0], radius - states[:, 1])  # the arc's heading at the nearest point
    assert np.abs(np.angle(np.exp(1j * (states[:, 2] - tangent)))).max() < 0.15


def _curved_corridor(radius: float, start: float, end: float, half_width: float) -> DiscField:
    """Walls of small posts either side of the left arc of `radius` [m] from the origin (heading east), from arc
    length `start` to `end` [m], `half_width` [m] from the arc to each wall's face, closed by a post at the end."""
    phi = np.arange(start, end, 0.03) / radius
    walls = [np.column_stack([r * np.sin(phi), radius - r * np.cos(phi)])
             for r in (radius - half_width - 0.05, radius + half_width + 0.05)]
    cap = np.array([[radius * math.sin(end / radius), radius * (1 - math.cos(end / radius))]])
    tip = cap + (0.3 + 0.12 + 0.1) * np.array([[math.cos(end / radius), math.sin(end / radius)]])
    centres = np.vstack(walls + [tip])
    return DiscField(centres, np.full(centres.shape[0], 0.05))


def test_the_retrace_starts_from_the_trail_point_nearest_the_robot() -> None:
    """A robot that has backed 0.3 m straight off the end of its trail (an earlier manoeuvre) retraces from where
    it stands onto the trail and along it, not forward to the trail's end first."""
    trail, end = _arc_trail(0.8, 1.6)
    x = arcs(end, -PARAMS.speed, 0.0, 12, DT)[-1]
    x[3] = 0.0
    commands, states = retrace(x, trail, PARAMS, DT)
    retraced = commands.shape[0] * PARAMS.speed * DT
    assert retraced >= PARAMS.retrace_m - PARAMS.speed * DT - 1e-9
    along = np.linalg.norm(trail[:, None, :] - states[None, :, :2], axis=2).argmin(axis=0)  # trail index passed
    assert along[0] < int(np.linalg.norm(trail - end[:2], axis=1).argmin()) - 5 and np.all(np.diff(along) <= 0)
    assert np.min(np.linalg.norm(states[-1, :2] - trail, axis=1)) < 0.03


def test_in_a_curved_dead_end_the_retrace_backs_the_robot_out_where_nothing_else_can() -> None:
    """The wedge the sweeps traced after the route was replanned behind the robot: it drove into a curved dead
    end barely wider than its capsule. Turning in place swings an end into a wall, backing straight leaves the
    curve into the outer wall, the route lies behind: no motion faces it. Backing along its trail does, then
    turns toward the route in the open, h never below the floor."""
    b = barrier(load_config())
    trail, x = _arc_trail(0.8, 1.2)
    field = _curved_corridor(0.8, 0.5, 1.2, b.r_v + 0.06)
    h_of = _h_of(field)
    h_now = float(h_of(x[None])[0])
    assert h_now > 0.0
    target = np.array([-0.5, 1.0])  # the route back, out of the corridor's mouth and off to the left
    assert h_of(arcs(x, -PARAMS.speed, 0.0, 20, DT)).min() < 0.0  # backing straight for 0.5 m hits a wall
    assert h_of(arcs(x, 0.0, PARAMS.turn_rate, 10, DT)).min() < 0.0  # so does turning in place
    without = choose(x, h_now, target, h_of, PARAMS, DT)
    m = choose(x, h_now, target, h_of, PARAMS, DT, trail)
    assert m is not None and m.retraced >= PARAMS.retrace_m - PARAMS.speed * DT - 1e-9
    back = int(round(m.retraced / (PARAMS.speed * DT)))
    assert np.all(m.commands[:back, 0] == -PARAMS.speed) and np.all(m.commands[back:, 0] == 0.0)
    assert m.error < 0.1 and (without is None or without.error > 0.5)
    assert h_of(_drive(x, m.commands)).min() >= min(h_now, 0.0) - H_TOLERANCE


def _perception_in(field: DiscField, x: np.ndarray, target: np.ndarray) -> Perception:
    """The perception at x in `field`, the reference a straight line from x to target."""
    sample = field.sample(float(x[0]), float(x[1]))
    h, lf, lg = barrier(load_config()).evaluate(x, field, sample)
    t = np.linspace(0.0, 5.0, 101)
    route = Trajectory.from_samples(0.0, t, x[:2] + np.outer(t / 5.0, target - x[:2]))
    return Perception(x=x, field=field, d_o=sample.d, grad=sample.grad, h=h, lf=lf, lg=lg, traj=route, t=0.0,
                      goal=target)


def test_the_wrapped_tracker_retraces_the_trail_it_drove_and_only_that() -> None:
    """The wrapper keeps where the tracker drove it forward: driven into the curved dead end, then held there,
    its manoeuvre backs along the curve (turning while reversing); with retrace_m = 0 it has none to offer."""
    trail, x_end = _arc_trail(0.8, 1.2)
    field = _curved_corridor(0.8, 0.5, 1.2, barrier(load_config()).r_v + 0.06)
    target = np.array([-0.5, 1.0])
    for overrides, retraces in (([], True), (["unstick.retrace_m=0"], False)):
        cfg = load_config(overrides=overrides)
        controller = make_controller("pd", cfg)
        for xy, theta in zip(trail[::5], np.arange(0.0, 1.2 + 1e-9, 0.1) / 0.8, strict=False):
            controller.act(_perception_in(field, np.array([xy[0], xy[1], theta, 0.5]), target), np.zeros(2), 1.0)
        p = _perception_in(field, x_end, target)
        held = int(round(cfg.unstick.after_s / cfg.rates.control_dt))
        steps = [controller.act(p, np.array([3.0, 1.8]), 1.0) for _ in range(held + 20)][held - 1:]
        backing_on_a_curve = all(s.v_floor is not None and abs(s.u[1]) > 0.1 for s in steps[5:])
        assert steps[0].v_floor == -cfg.unstick.speed or not retraces
        assert backing_on_a_curve == retraces  # turning while it backs: the curve it came by, not a line
        assert controller.diagnostics()["unstick_retraces"] == int(retraces)
