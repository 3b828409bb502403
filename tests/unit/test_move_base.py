"""move_base around the DWA on hand-built grids, closed loop on an ideal unicycle: the recovery ladder in a room
it cannot leave, a clearing recovery that frees a route, a corridor it must pass and a wall it must not touch."""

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
