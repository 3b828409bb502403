"""Dynamic Window Approach baseline (Fox, Burgard & Thrun 1997) on the sensed distance field.

Steps each control cycle:
 1. dynamic_window: the (v, omega) reachable within one control period dt under a_max and omega_accel_max,
    intersected with the robot's limits;
 2. rollouts: every sampled (v, omega) held for predict_time [s] from the current pose (vectorised);
 3. dist (Fox's clearance): the free length of each sample's ARC (its curvature omega / v, traced for up to
    clearance_max metres whatever the speed), so stopping in front of an obstacle does not score as safe;
 4. admissible: the rollout keeps d_o - r_v > 0 and v <= sqrt(2 |a_min| dist) (it can still brake in time);
 5. objective: heading (toward a look-ahead target on the planner's path, or the goal) + dist + velocity
    + path (progress toward that target), each scaled to [0, 1] and weighted;
 6. command u = [a, omega] with a = (v_des - v) / dt clipped to the bounds (same convention as the other Lambda).
No admissible sample: brake as hard as allowed and turn toward the target (recovery), flagged.

Pure: numpy only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cbfsac_cli.control.unicycle import InputBounds, wrap_angle
from cbfsac_cli.geometry.field import DistanceField


@dataclass(frozen=True)
class DWAParams:
    """DWA settings.

    dt: control period [s]; predict_time: rollout length [s]; rollout_dt: rollout step [s].
    v_samples, omega_samples: grid of the dynamic window [-]. omega_accel_max: turn-rate change limit [rad/s^2].
    heading_weight, clearance_weight, velocity_weight, path_weight: objective weights [-].
    clearance_max: arc length traced for dist; a free arc this long scores full [m]. r_v: robot radius [m].
    clearance_margin: least d_o - r_v a rollout must keep to be admissible [m] (covers the rollout step).
    lookahead: distance along the path ahead of its closest point used as heading target [m].
    goal_tolerance: distance to the goal at which the robot stops [m].
    """

    dt: float
    predict_time: float
    rollout_dt: float
    v_samples: int
    omega_samples: int
    omega_accel_max: float
    heading_weight: float
    clearance_weight: float
    velocity_weight: float
    path_weight: float
    clearance_max: float
    clearance_margin: float
    r_v: float
    lookahead: float
    goal_tolerance: float


@dataclass(frozen=True)
class DWAInfo:
    """v_des [m/s], omega [rad/s] chosen; admissible: count of admissible samples; recovery: none was."""

    v_des: float
    omega: float
    admissible: int
    recovery: bool


def dynamic_window(v: float, omega: float, params: DWAParams, bounds: InputBounds) -> tuple[np.ndarray, np.ndarray]:
    """Sampled speeds (nv,) [m/s] and turn rates (nw,) [rad/s] reachable within dt."""
    v_lo = max(bounds.v_min, v + bounds.a_min * params.dt)
    v_hi = min(bounds.v_max, v + bounds.a_max * params.dt)
    w_lo = max(-bounds.omega_max, omega - params.omega_accel_max * params.dt)
    w_hi = min(bounds.omega_max, omega + params.omega_accel_max * params.dt)
    vs = np.linspace(v_lo, max(v_lo, v_hi), params.v_samples)
    return vs, np.linspace(w_lo, max(w_lo, w_hi), params.omega_samples)


def rollouts(x: np.ndarray, v: np.ndarray, omega: np.ndarray, params: DWAParams) -> tuple[np.ndarray, np.ndarray]:
    """Positions (k, m, 2) [m] and final headings (k,) [rad] of k constant-(v, omega) rollouts of m steps."""
    steps = max(1, int(round(params.predict_time / params.rollout_dt)))
    t = params.rollout_dt * np.arange(1, steps + 1)
    theta = x[2] + omega[:, None] * t[None, :]
    mid = theta - 0.5 * omega[:, None] * params.rollout_dt  # midpoint heading of each step
    dx = np.cumsum(v[:, None] * np.cos(mid) * params.rollout_dt, axis=1)
    dy = np.cumsum(v[:, None] * np.sin(mid) * params.rollout_dt, axis=1)
    return np.stack([x[0] + dx, x[1] + dy], axis=-1), theta[:, -1]


def target_point(x: np.ndarray, goal: np.ndarray, path: np.ndarray | None, lookahead: float) -> np.ndarray:
    """The heading target: `lookahead` [m] along `path` (m, 2) past its point closest to the robot, else goal."""
    if path is None or len(path) < 2:
        return np.asarray(goal, dtype=float)
    k = int(np.argmin(np.linalg.norm(path - x[:2], axis=1)))
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path[k:], axis=0), axis=1))])
    j = min(int(np.searchsorted(s, lookahead)), s.size - 1)
    return path[k + j]


def arc_free_length(
    x: np.ndarray, v: np.ndarray, omega: np.ndarray, field: DistanceField, params: DWAParams, bounds: InputBounds
) -> np.ndarray:
    """Free length (k,) [m] of each sample's arc, up to clearance_max: where d_o - r_v first drops to 0.

    The curvature of a sample is omega / v; a sample at v ~ 0 takes the curvature it would have at the slowest
    speed one period of acceleration reaches (a_max dt), so turning on the spot still traces a meaningful arc.
    """
    step = 0.5 * params.rollout_dt * bounds.v_max  # same spatial resolution as a full-speed rollout
    length = step * np.arange(1, int(np.ceil(params.clearance_max / step)) + 1)
    kappa = omega / np.maximum(v, bounds.a_max * params.dt)
    theta = x[2] + kappa[:, None] * length[None, :]
    mid = theta - 0.5 * kappa[:, None] * step
    pts = np.stack([x[0] + np.cumsum(np.cos(mid) * step, axis=1), x[1] + np.cumsum(np.sin(mid) * step, axis=1)], -1)
    free = field.distance(pts.reshape(-1, 2)).reshape(pts.shape[:2]) - params.r_v > 0.0
    first_hit = np.where(free.all(axis=1), length.size, np.argmin(free, axis=1))
    return np.minimum(np.concatenate([[0.0], length])[first_hit], params.clearance_max)


def dwa_control(
    x: np.ndarray,
    omega_prev: float,
    goal: np.ndarray,
    field: DistanceField,
    params: DWAParams,
    bounds: InputBounds,
    path: np.ndarray | None = None,
) -> tuple[np.ndarray, DWAInfo]:
    """u = [a, omega] [m/s^2, rad/s] from state x = [x, y, theta, v] and the last commanded omega_prev."""
    v = float(x[3])
    goal = np.asarray(goal, dtype=float)
    if np.linalg.norm(goal - x[:2]) < params.goal_tolerance:
        return _command(v, 0.0, v + bounds.a_min * params.dt, params, bounds, 0, False)
    vs, ws = dynamic_window(v, omega_prev, params, bounds)
    v_all, w_all = (grid.ravel() for grid in np.meshgrid(vs, ws, indexing="ij"))
    points, theta_end = rollouts(x, v_all, w_all, params)
    clearance = field.distance(points.reshape(-1, 2)).reshape(points.shape[:2]).min(axis=1) - params.r_v
    dist = arc_free_length(x, v_all, w_all, field, params, bounds)
    # Fox et al.: admissible if the robot can still stop within the free distance ahead.
    admissible = (clearance > params.clearance_margin) & (v_all <= np.sqrt(2.0 * -bounds.a_min * dist) + 1e-9)
    target = target_point(x, goal, path, params.lookahead)
    if not admissible.any():
        bearing = math.atan2(target[1] - x[1], target[0] - x[0])
        omega = float(np.clip(wrap_angle(bearing - x[2]) / params.dt, ws[0], ws[-1]))
        return _command(v, omega, vs[0], params, bounds, 0, True)
    score = _objective(points, theta_end, v_all, dist, target, x, params, bounds)
    best = int(np.argmax(np.where(admissible, score, -np.inf)))
    return _command(v, float(w_all[best]), float(v_all[best]), params, bounds, int(admissible.sum()), False)


def _objective(
    points: np.ndarray,
    theta_end: np.ndarray,
    v_all: np.ndarray,
    dist: np.ndarray,
    target: np.ndarray,
    x: np.ndarray,
    params: DWAParams,
    bounds: InputBounds,
) -> np.ndarray:
    """Weighted sum of the four terms, each in [0, 1] (higher is better)."""
    end = points[:, -1, :]
    bearing = np.arctan2(target[1] - end[:, 1], target[0] - end[:, 0])
    heading = 1.0 - np.abs(wrap_angle(bearing - theta_end)) / math.pi
    clear = dist / params.clearance_max
    velocity = v_all / bounds.v_max
    # Progress toward the target (a point on the planner's path, or the goal), not distance to the path itself:
    # rewarding closeness to the path would pin the robot on it in front of a newly seen obstacle.
    reach = bounds.v_max * params.predict_time
    gain = np.linalg.norm(target - x[:2]) - np.linalg.norm(target - end, axis=1)
    track = np.clip(0.5 + 0.5 * gain / reach, 0.0, 1.0)
    return (
        params.heading_weight * heading
        + params.clearance_weight * clear
        + params.velocity_weight * velocity
        + params.path_weight * track
    )


def _command(
    v: float, omega: float, v_des: float, params: DWAParams, bounds: InputBounds, admissible: int, recovery: bool
) -> tuple[np.ndarray, DWAInfo]:
    a = float(np.clip((v_des - v) / params.dt, bounds.a_min, bounds.a_max))
    omega = float(np.clip(omega, -bounds.omega_max, bounds.omega_max))
    return np.array([a, omega]), DWAInfo(v_des=v_des, omega=omega, admissible=admissible, recovery=recovery)
