"""move_base around the DWA on hand-built grids, closed loop on an ideal unicycle: the recovery ladder in a room
it cannot leave, a clearing recovery that frees a route, a corridor it must pass and a wall it must not touch, the
spin before a narrow gap and the oscillation watchdog there, and obstacles marked only within obstacle_range."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from _control_helpers import DWA_PARAMS

from cbfsac_cli.control.move_base import MoveBase, MoveBaseParams
from cbfsac_cli.planning import costmap as cm

RES = 0.05
#: Jackal chassis [m] (the padded footprint is 0.62 x 0.53 m).
CHASSIS = (0.508, 0.430)
PARAMS = MoveBaseParams(
    planner_frequency=20.0, controller_patience=15.0, planner_patience=5.0,
    recovery_behaviors=("conservative_reset", "rotate_recovery", "aggressive_reset", "rotate_recovery"),
    conservative_reset_distance=3.0, prune_distance=1.0, rotate_granularity=0.017, rotate_tolerance=0.10,
    costmap=cm.CostmapParams(footprint=DWA_PARAMS.footprint, inflation_radius=0.30, cost_scaling_factor=10.0,
                             obstacle_range=2.5, local_size=10.0),
)


def grid(shape: tuple[int, int], boxes: list[tuple[float, float, float, float]]) -> cm.SensedMap:
    """A sensed map from (0, 0) whose occupied cells have their centres in the boxes (x0, y0, x1, y1) [m]."""
    x = (np.arange(shape[0]) + 0.5) * RES
    y = (np.arange(shape[1]) + 0.5) * RES
    occupied = np.zeros(shape, dtype=bool)
    for x0, y0, x1, y1 in boxes:
        occupied |= ((x > x0 - 1e-6) & (x < x1 + 1e-6))[:, None] & ((y > y0 - 1e-6) & (y < y1 + 1e-6))[None, :]
    return cm.SensedMap(occupied=occupied, closed=np.zeros(shape, dtype=bool), origin=np.zeros(2), resolution=RES)


def touches(pose: np.ndarray, sensed: cm.SensedMap) -> bool:
    """Whether the chassis rectangle at pose covers any part of an occupied cell (points 1 cm apart)."""
    u, w = np.meshgrid(np.linspace(-CHASSIS[0] / 2, CHASSIS[0] / 2, 52), np.linspace(-CHASSIS[1] / 2, CHASSIS[1] / 2,
                                                                                    44), indexing="ij")
    c, s = math.cos(pose[2]), math.sin(pose[2])
    pts = np.column_stack([pose[0] + c * u.ravel() - s * w.ravel(), pose[1] + s * u.ravel() + c * w.ravel()])
    ij = np.floor(pts / RES).astype(int)
    inside = np.all((ij >= 0) & (ij < np.array(sensed.occupied.shape)), axis=1)
    return bool(sensed.occupied[ij[inside, 0], ij[inside, 1]].any())


def drive(mb: MoveBase, sensed: cm.SensedMap, pose: np.ndarray, goal: np.ndarray, seconds: float,
          dt: float = 0.1) -> tuple[list[np.ndarray], list[str]]:
    """Closed loop: commands held for dt on the unicycle, speed ramped at 3 m/s^2 (the Jackal's), until within
    0.3 m of the goal. Returns the poses and the command kinds."""
    pose, v, w = pose.astype(float), 0.0, 0.0
    poses, kinds = [pose.copy()], []
    for k in range(int(seconds / dt)):
        cmd = mb.step(pose, np.array([v, w]), sensed, goal, k * dt)
        kinds.append(cmd.kind)
        v, w = v + float(np.clip(cmd.vx - v, -3.0 * dt, 3.0 * dt)), cmd.vtheta
        for _ in range(5):
            pose = pose + dt / 5 * np.array([v * math.cos(pose[2]), v * math.sin(pose[2]), w])
        poses.append(pose.copy())
        if np.linalg.norm(pose[:2] - goal) < 0.3:
            break
    return poses, kinds


def runs(kinds: list[str]) -> list[str]:
    """Consecutive repeats collapsed."""
    return [k for i, k in enumerate(kinds) if i == 0 or kinds[i - 1] != k]


def test_recovery_ladder_runs_in_order_then_aborts_in_a_room_it_cannot_leave() -> None:
    room = grid((100, 100), [(1.475, 1.475, 3.525, 1.475), (1.475, 3.525, 3.525, 3.525),
                             (1.475, 1.475, 1.475, 3.525), (3.525, 1.475, 3.525, 3.525)])
    mb = MoveBase(replace(PARAMS, planner_patience=1.0), DWA_PARAMS)
    start = np.array([2.5, 2.5, 0.0])
    poses, kinds = drive(mb, room, start, np.array([4.5, 2.5]), 40.0)
    assert runs(kinds) == ["stop", "conservative_reset", "stop", "rotate_recovery", "stop", "aggressive_reset",
                           "stop", "rotate_recovery", "stop", "aborted"]
    assert mb.state == "ABORTED" and mb.counters.aborted and mb.counters.recoveries == 4
    turned = [p[2] for p, k in zip(poses[1:], kinds, strict=True) if k == "rotate_recovery"]
    assert max(turned) - start[2] > 1.9 * math.pi  # each rotation is a full counter-clockwise turn
    assert np.allclose([p[:2] for p in poses], start[:2])  # it never drove


def test_conservative_reset_forgets_a_far_wall_and_a_plan_resets_the_ladder() -> None:
    # a wall across the whole map 4 m ahead: beyond the 3 m square the first recovery keeps, and beyond
    # obstacle_range, so it stays forgotten while the robot is far from it
    world = grid((100, 160), [(0.0, 5.0, 5.0, 5.05)])
    mb = MoveBase(replace(PARAMS, planner_patience=1.0), DWA_PARAMS)
    poses, kinds = drive(mb, world, np.array([2.5, 1.0, math.pi / 2]), np.array([2.5, 7.0]), 2.5)
    assert runs(kinds) == ["stop", "conservative_reset", "forward"]
    assert mb.recovery_index == 0 and mb.state == "CONTROLLING"
    assert poses[-1][1] > poses[0][1] + 0.1


def test_passes_a_corridor_without_touching_it() -> None:
    # walls 1.05 m apart (cell centres) for 3.2 m, the robot starting inside
    world = grid((80, 120), [(1.475, 0.3, 1.475, 3.5), (2.525, 0.3, 2.525, 3.5)])
    goal = np.array([2.0, 5.0])
    poses, _ = drive(MoveBase(PARAMS, DWA_PARAMS), world, np.array([2.0, 0.6, math.pi / 2]), goal, 40.0)
    assert np.linalg.norm(poses[-1][:2] - goal) < 0.3
    assert not any(touches(p, world) for p in poses)


def test_goes_round_a_wall_without_touching_it() -> None:
    world = grid((100, 160), [(0.9, 3.0, 3.5, 3.1)])  # across the straight line to the goal
    goal = np.array([2.0, 5.5])
    poses, _ = drive(MoveBase(PARAMS, DWA_PARAMS), world, np.array([2.0, 1.0, math.pi / 2]), goal, 60.0)
    assert np.linalg.norm(poses[-1][:2] - goal) < 0.3
    assert not any(touches(p, world) for p in poses)


def gap_wall(gap: float) -> cm.SensedMap:
    """A 0.3 m thick wall across the map at y = 3 m with an opening `gap` [m] wide between occupied cell centres
    around x = 2.5 m: open space before it, as before most BARN fields."""
    half = 0.5 * gap
    return grid((100, 140), [(0.0, 3.0, 2.5 - half, 3.3), (2.5 + half, 3.0, 5.0, 3.3)])


def test_rotates_in_place_before_a_narrow_gap_reached_through_open_space() -> None:
    # With BARN's weights, entering a gap whose walls put the footprint's outline on inflated cells costs more
    # than the metre a 2 s rollout gains, and a rotation in open space costs nothing: the robot stops at the
    # mouth and turns there; a gap wide enough for a cost-free outline (> 1.13 m) it drives through.
    start, goal = np.array([2.5, 1.0, math.pi / 2]), np.array([2.5, 6.0])
    poses, kinds = drive(MoveBase(PARAMS, DWA_PARAMS), gap_wall(0.95), start, goal, 20.0)
    assert kinds.count("rotate") > 100 and poses[-1][1] < 2.6
    poses, kinds = drive(MoveBase(PARAMS, DWA_PARAMS), gap_wall(1.25), start, goal, 20.0)
    assert np.linalg.norm(poses[-1][:2] - goal) < 0.3 and "rotate" not in kinds


def test_oscillation_watchdog_starts_the_ladder_while_the_robot_spins_and_only_if_enabled() -> None:
    start, goal = np.array([2.5, 1.0, math.pi / 2]), np.array([2.5, 6.0])
    _, kinds = drive(MoveBase(PARAMS, DWA_PARAMS), gap_wall(0.95), start, goal, 20.0)
    assert set(kinds) <= {"forward", "rotate"}  # BARN's oscillation_timeout 0: legal spinning never recovers
    mb = MoveBase(replace(PARAMS, oscillation_timeout=5.0), DWA_PARAMS)
    poses, kinds = drive(mb, gap_wall(0.95), start, goal, 30.0)
    watch, since = start[:2], 0  # the cycle the robot last got 0.5 m from where the watch started
    for k, pose in enumerate(poses[:-1]):
        if np.linalg.norm(pose[:2] - watch) >= 0.5:
            watch, since = pose[:2], k
    first = kinds.index("conservative_reset")
    # more than 5 s (50 cycles) into the watch the state turns CLEARING (that cycle's rotation still goes out),
    # and the next cycle runs the first behaviour
    assert first == since + 52 and kinds[first - 1] == "rotate"
    recoveries = [k for k in runs(kinds) if k not in ("forward", "rotate", "stop")]
    assert recoveries == ["conservative_reset", "rotate_recovery", "aggressive_reset", "rotate_recovery"]
    assert mb.trigger == "oscillation"
    # each behaviour restarts the watch: the next one comes 5 s of spinning later, the spin outlives the ladder
    starts = [k for k in range(1, len(kinds)) if kinds[k] != kinds[k - 1] and kinds[k] in recoveries]
    assert all(b - a > 50 for a, b in zip(starts, starts[1:], strict=False))
    assert max(p[1] for p in poses) < 2.6


def test_oscillation_watchdog_stays_quiet_while_the_robot_makes_progress() -> None:
    world = grid((80, 120), [(1.475, 0.3, 1.475, 3.5), (2.525, 0.3, 2.525, 3.5)])
    mb = MoveBase(replace(PARAMS, oscillation_timeout=3.0), DWA_PARAMS)
    goal = np.array([2.0, 5.0])
    poses, _ = drive(mb, world, np.array([2.0, 0.6, math.pi / 2]), goal, 40.0)
    assert np.linalg.norm(poses[-1][:2] - goal) < 0.3 and mb.counters.recoveries == 0


def test_moving_oscillation_distance_resets_a_ladder_the_watchdog_started() -> None:
    mb = MoveBase(replace(PARAMS, oscillation_timeout=5.0), DWA_PARAMS)
    mb.oscillation_xy, mb.last_oscillation_reset = np.array([1.0, 1.0]), 0.0
    mb.trigger, mb.recovery_index = "oscillation", 2
    mb._watch_oscillation(np.array([1.0, 1.45, 0.0]), 7.0)  # 0.45 m: the watch goes on
    assert mb.recovery_index == 2 and mb.last_oscillation_reset == 0.0
    mb._watch_oscillation(np.array([1.0, 1.5, 0.0]), 8.0)
    assert mb.recovery_index == 0 and mb.last_oscillation_reset == 8.0
    assert np.allclose(mb.oscillation_xy, [1.0, 1.5])
    mb.trigger, mb.recovery_index = "controlling", 2  # another trigger's ladder is not the watchdog's to reset
    mb._watch_oscillation(np.array([1.0, 2.1, 0.0]), 9.0)
    assert mb.recovery_index == 2


def test_obstacles_enter_the_costmaps_only_within_obstacle_range_and_leave_with_the_sensed_map() -> None:
    world = grid((100, 160), [(0.0, 5.0, 5.0, 5.05)])  # a wall 4 m ahead of the robot
    mb = MoveBase(replace(PARAMS, mark_within_range=True), DWA_PARAMS)
    wall = (slice(0, 100), slice(100, 101))
    assert not (mb._costmap(world, np.array([2.5, 1.0, 0.0]))[wall] == cm.LETHAL).any()
    near = mb._costmap(world, np.array([2.5, 3.0, 0.0]))  # 2 m from the wall: its cells within 2.5 m are marked
    assert (near[40:60, 100] == cm.LETHAL).all() and not (near[:5, 100] == cm.LETHAL).any()
    far = mb._costmap(world, np.array([2.5, 1.0, 0.0]))  # marks stay when the robot leaves
    assert (far[40:60, 100] == cm.LETHAL).all()
    gone = cm.SensedMap(np.zeros_like(world.occupied), world.closed, world.origin, world.resolution)
    assert not (mb._costmap(gone, np.array([2.5, 3.0, 0.0])) == cm.LETHAL).any()
    every = MoveBase(PARAMS, DWA_PARAMS)._costmap(world, np.array([2.5, 1.0, 0.0]))
    assert (every[:, 100] == cm.LETHAL).all()
