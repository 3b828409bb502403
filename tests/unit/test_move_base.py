"""move_base around the DWA on hand-built grids, closed loop on an ideal unicycle: the recovery ladder in a room
it cannot leave, a clearing recovery that frees a route, a corridor it must pass and a wall it must not touch, the
spin before a narrow gap and the oscillation watchdog there, and the costmaps' own obstacle layer fed by the
scans."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from _control_helpers import DWA_PARAMS

from cbfsac_cli.control.interface import ScanPoints, SensedMap
from cbfsac_cli.dwa import costmap as cm
from cbfsac_cli.dwa.move_base import MoveBase, MoveBaseParams

RES = 0.05
#: Jackal chassis [m] (the padded footprint is 0.62 x 0.53 m).
CHASSIS = (0.508, 0.430)
PARAMS = MoveBaseParams(
    planner_frequency=20.0, controller_patience=15.0, planner_patience=5.0,
    recovery_behaviors=("conservative_reset", "rotate_recovery", "aggressive_reset", "rotate_recovery"),
    conservative_reset_distance=3.0, prune_distance=1.0, rotate_granularity=0.017, rotate_tolerance=0.10,
    costmap=cm.CostmapParams(footprint=DWA_PARAMS.footprint, inflation_radius=0.30, cost_scaling_factor=10.0,
                             obstacle_range=2.5, local_size=10.0),
    oscillation_timeout=0.0, oscillation_distance=0.5, obstacle_layer=False, raytrace_range=3.0,
)


def grid(shape: tuple[int, int], boxes: list[tuple[float, float, float, float]]) -> SensedMap:
    """A sensed map from (0, 0) whose occupied cells have their centres in the boxes (x0, y0, x1, y1) [m]."""
    x = (np.arange(shape[0]) + 0.5) * RES
    y = (np.arange(shape[1]) + 0.5) * RES
    occupied = np.zeros(shape, dtype=bool)
    for x0, y0, x1, y1 in boxes:
        occupied |= ((x > x0 - 1e-6) & (x < x1 + 1e-6))[:, None] & ((y > y0 - 1e-6) & (y < y1 + 1e-6))[None, :]
    return SensedMap(occupied=occupied, closed=np.zeros(shape, dtype=bool), origin=np.zeros(2), resolution=RES)


def touches(pose: np.ndarray, sensed: SensedMap) -> bool:
    """Whether the chassis rectangle at pose covers any part of an occupied cell (points 1 cm apart)."""
    u, w = np.meshgrid(np.linspace(-CHASSIS[0] / 2, CHASSIS[0] / 2, 52), np.linspace(-CHASSIS[1] / 2, CHASSIS[1] / 2,
                                                                                    44), indexing="ij")
    c, s = math.cos(pose[2]), math.sin(pose[2])
    pts = np.column_stack([pose[0] + c * u.ravel() - s * w.ravel(), pose[1] + s * u.ravel() + c * w.ravel()])
    ij = np.floor(pts / RES).astype(int)
    inside = np.all((ij >= 0) & (ij < np.array(sensed.occupied.shape)), axis=1)
    return bool(sensed.occupied[ij[inside, 0], ij[inside, 1]].any())


def drive(mb: MoveBase, sensed: SensedMap, pose: np.ndarray, goal: np.ndarray, seconds: float,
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


def gap_wall(gap: float) -> SensedMap:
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


def test_with_the_obstacle_layer_the_costmaps_come_from_the_scans_and_a_clearing_empties_them() -> None:
    wall = grid((100, 160), [(0.0, 5.0, 5.0, 5.05)])  # in the sensed map, not in any scan
    pose = np.array([2.5, 3.0, math.pi / 2])
    scan = ScanPoints(origin=np.array([2.5, 3.12]), points=np.array([[2.5, 4.0], [2.5, 7.9]]))
    sensed = replace(wall, scan=scan)
    mb = MoveBase(replace(PARAMS, obstacle_layer=True), DWA_PARAMS)
    cost = mb._costmap(sensed, pose)
    assert cost[50, 80] == cm.LETHAL  # the return 0.88 m ahead
    assert (cost == cm.LETHAL).sum() == 1  # not the sensed wall, not the return beyond obstacle_range
    mb._clearing(np.array([2.5, 0.5, 0.0]), sensed, cost, 0.0)  # conservative_reset 2.5 m behind: 3 m square
    assert mb.layer is not None and not mb.layer.lethal.any()
    unscanned = MoveBase(replace(PARAMS, obstacle_layer=True), DWA_PARAMS)._costmap(wall, pose)
    assert (unscanned[:, 100] == cm.LETHAL).all()  # no scan given: the sensed map, as with the layer off


def test_finds_the_gap_in_a_wall_of_cylinders_on_the_obstacle_layer_its_lidar_builds() -> None:
    # BARN's obstacles (cylinders of 0.075 m radius on a 0.15 m grid) as a wall across the straight line to the
    # goal, with a 1.5 m gap between centres 1 m to the side, seen only by a 720-beam 270-degree LiDAR 0.12 m
    # ahead of the centre: the sensed map stays empty, so the costmaps hold only what the layer marks
    from cbfsac_cli.geometry.raycast import beam_angles, cast_circles

    xs = np.arange(0.0, 4.01, 0.15)
    xs = xs[np.abs(xs - 3.0) > 0.75 - 1e-9]
    centres = np.column_stack([xs, np.full(xs.size, 2.5)])
    empty = grid((80, 120), [])
    mb = MoveBase(replace(PARAMS, obstacle_layer=True), DWA_PARAMS)
    pose, v, w, dt, goal = np.array([2.0, 0.6, math.pi / 2]), 0.0, 0.0, 0.1, np.array([2.0, 5.0])
    beams = beam_angles(270.0, 720)
    closest = math.inf
    for k in range(400):
        sensor = pose[:2] + 0.12 * np.array([math.cos(pose[2]), math.sin(pose[2])])
        angles = pose[2] + beams
        ranges = cast_circles(sensor, angles, centres, 0.075, 30.0)
        hit = ranges < 30.0
        points = sensor + ranges[hit, None] * np.column_stack([np.cos(angles[hit]), np.sin(angles[hit])])
        cmd = mb.step(pose, np.array([v, w]), replace(empty, scan=ScanPoints(sensor, points)), goal, k * dt)
        v, w = v + float(np.clip(cmd.vx - v, -3.0 * dt, 3.0 * dt)), cmd.vtheta
        for _ in range(5):
            pose = pose + dt / 5 * np.array([v * math.cos(pose[2]), v * math.sin(pose[2]), w])
        c, s = math.cos(pose[2]), math.sin(pose[2])
        body = (centres - pose[:2]) @ np.array([[c, -s], [s, c]])  # cylinder centres in the robot frame
        outside = np.maximum(np.abs(body) - np.array(CHASSIS) / 2, 0.0)
        closest = min(closest, float(np.linalg.norm(outside, axis=1).min()))
        if np.linalg.norm(pose[:2] - goal) < 0.3:
            break
    assert np.linalg.norm(pose[:2] - goal) < 0.3
    assert closest > 0.075  # the chassis never reached a cylinder's surface
