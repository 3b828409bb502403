"""The DWA baseline: base_local_planner's TrajectoryPlanner with dwa = true (the BARN organisers' DWA).

Each control cycle (findBestPath / createTrajectories):
 1. the window: vx in [max(min_vel_x, vx - acc_lim_x T), max(min(max_vel_x', vx + acc_lim_x T), min_vel_x)],
    vtheta in [vtheta -/+ acc_lim_theta T] within +-max_vel_theta, T = sim_period (one control period) and
    max_vel_x' = min(max_vel_x, goal distance / sim_time);
 2. rollouts: each sample (vx_samples speeds x (0, then vtheta_samples - 1 turn rates), then vtheta_samples
    rotations in place at |vtheta| >= min_in_place_vel_theta) simulated for sim_time from the current pose and
    velocity, ramping to the sample at the acceleration limits, one point per sim_granularity [m] or
    angular_sim_granularity [rad] of motion, the current pose first;
 3. scoring: a rollout is illegal (-1) when a point leaves the local costmap or the footprint's outline touches a
    LETHAL cell, and has no path (-2) when a point's path or goal distance is unreachable; otherwise its cost is
    pdist_scale * path distance + gdist_scale * goal distance (both at its last point, in cells) +
    occdist_scale * the largest cell cost (0-254) under its centre and outline; meter_scoring multiplies the two
    distance scales by the resolution, so distances count in metres, and leaves occdist_scale as it is (ROS
    Melodic's TrajectoryPlanner::reconfigure, the version BARN runs; ros-planning/navigation PR #1000;
    scale_occdist scales it too, as earlier releases did);
 4. choice: the cheapest legal forward rollout; a rotation in place replaces it when it costs no more (or no
    forward one is legal) and looks, heading_lookahead ahead of its end, closest to the goal (goal distance),
    skipping a direction barred by the oscillation flags; with none legal it backs up at escape_vel (escaping:
    no forward samples until the robot has moved escape_reset_dist or turned escape_reset_theta). A back-up
    that fails only on the footprint is still taken (cost 1), as in base_local_planner.
Oscillation flags: choosing a rotation twice in one direction bars the other direction until the robot has moved
oscillation_reset_dist from where it last rotated.

Pure: numpy and numba only. Poses are (x, y, theta) [m, m, rad]; velocities (vx, vtheta) [m/s, rad/s].
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba
import numpy as np

from cbfsac_cli.control.unicycle import wrap_angle

LETHAL = 254
#: Cell value beyond the local costmap (worldToMap fails there).
OFF_MAP = 255
#: Result codes of an illegal rollout: the footprint hits something / no path to the goal.
ILLEGAL, NO_PATH = -1.0, -2.0


@dataclass(frozen=True)
class DWAParams:
    """TrajectoryPlannerROS settings (its parameter names; BARN's values in configs/default.toml [dwa]).

    acc_lim_x [m/s^2], acc_lim_theta [rad/s^2]; max_vel_x, min_vel_x [m/s]; max_vel_theta, min_vel_theta,
    min_in_place_vel_theta [rad/s]; escape_vel: back-up speed (< 0) [m/s]; sim_time: rollout length [s];
    sim_granularity [m], angular_sim_granularity [rad]: rollout point spacing; vx_samples, vtheta_samples [-];
    pdist_scale, gdist_scale, occdist_scale: cost weights as configured [-]; meter_scoring: multiply the two
    distance weights by the resolution; scale_occdist: occdist_scale too; heading_lookahead [m];
    oscillation_reset_dist, escape_reset_dist [m]; escape_reset_theta [rad]; sim_period: one control period [s];
    footprint: (k, 2) padded polygon in the robot frame [m].
    """

    acc_lim_x: float
    acc_lim_theta: float
    max_vel_x: float
    min_vel_x: float
    max_vel_theta: float
    min_vel_theta: float
    min_in_place_vel_theta: float
    escape_vel: float
    sim_time: float
    sim_granularity: float
    angular_sim_granularity: float
    vx_samples: int
    vtheta_samples: int
    pdist_scale: float
    gdist_scale: float
    occdist_scale: float
    meter_scoring: bool
    scale_occdist: bool
    heading_lookahead: float
    oscillation_reset_dist: float
    escape_reset_dist: float
    escape_reset_theta: float
    sim_period: float
    footprint: np.ndarray


@dataclass(frozen=True)
class LocalMap:
    """The rolling local costmap and its MapGrids.

    cost: (nx, ny) uint8 cell costs; path_dist, goal_dist: (nx, ny) distances [cells] to the plan / the local
    goal (inf: unreachable); origin: (2,) world corner of cell (0, 0) [m]; resolution [m]; impossible: any
    distance at least this is unreachable (the cell count, base_local_planner's obstacleCosts)."""

    cost: np.ndarray
    path_dist: np.ndarray
    goal_dist: np.ndarray
    origin: np.ndarray
    resolution: float

    @property
    def impossible(self) -> float:
        return float(self.cost.size)


@dataclass(frozen=True)
class Rollouts:
    """k simulated trajectories: poses (k, m, 3) [m, m, rad], count (k,) of valid points, samples vx, vtheta."""

    poses: np.ndarray
    count: np.ndarray
    vx: np.ndarray
    vtheta: np.ndarray


@dataclass(frozen=True)
class Choice:
    """The command (vx [m/s], vtheta [rad/s]), its rollout's cost (< 0: no legal trajectory) and its kind:
    forward | rotate | escape."""

    vx: float
    vtheta: float
    cost: float
    kind: str

    @property
    def valid(self) -> bool:
        return self.cost >= 0.0


def _ramp(v0: float, target: np.ndarray, step: np.ndarray) -> np.ndarray:
    """v0 moved toward `target` by at most `step` (computeNewVelocity after a given number of updates)."""
    gap = target - v0
    return np.where(np.abs(gap) <= step, target, v0 + np.sign(gap) * step)


def rollouts(pose: np.ndarray, vel: np.ndarray, vx: np.ndarray, vtheta: np.ndarray, params: DWAParams) -> Rollouts:
    """generateTrajectory's points for samples (vx, vtheta) (k,) from pose (3,) at velocity vel (2,)."""
    vx, vtheta = np.asarray(vx, dtype=float), np.asarray(vtheta, dtype=float)
    steps = np.maximum(1, (np.maximum(np.abs(vx) * params.sim_time / params.sim_granularity,
                                      np.abs(vtheta) / params.angular_sim_granularity) + 0.5).astype(int))
    dt = params.sim_time / steps
    j = np.arange(1, int(steps.max()))[None, :]  # updates before point j
    v_j = _ramp(float(vel[0]), vx[:, None], params.acc_lim_x * dt[:, None] * j)
    w_j = _ramp(float(vel[1]), vtheta[:, None], params.acc_lim_theta * dt[:, None] * j)
    zero = np.zeros((vx.size, 1))
    theta = pose[2] + np.concatenate([zero, np.cumsum(w_j * dt[:, None], axis=1)], axis=1)
    x = pose[0] + np.concatenate([zero, np.cumsum(v_j * np.cos(theta[:, :-1]) * dt[:, None], axis=1)], axis=1)
    y = pose[1] + np.concatenate([zero, np.cumsum(v_j * np.sin(theta[:, :-1]) * dt[:, None], axis=1)], axis=1)
    return Rollouts(poses=np.stack([x, y, theta], axis=-1), count=steps, vx=vx, vtheta=vtheta)


def outline_points(footprint: np.ndarray, spacing: float) -> np.ndarray:
    """Points (n, 2) along the closed polygon's edges, at most `spacing` [m] apart, corners included."""
    parts = []
    for a, b in zip(footprint, np.roll(footprint, -1, axis=0), strict=True):
        n = max(1, math.ceil(float(np.linalg.norm(b - a)) / spacing))
        parts.append(a + np.linspace(0.0, 1.0, n, endpoint=False)[:, None] * (b - a))
    return np.vstack(parts)


def _padded(grid: np.ndarray, fill: float, dtype: type, border: int = 1) -> np.ndarray:
    """`grid` with a border `border` cells wide of `fill` (what lies beyond the local costmap)."""
    out = np.full((grid.shape[0] + 2 * border, grid.shape[1] + 2 * border), fill, dtype=dtype)
    out[border:-border, border:-border] = grid
    return out


def _lookup(padded: np.ndarray, xy: np.ndarray, local: LocalMap) -> np.ndarray:
    """Values of a grid padded by one cell at world points xy (..., 2); off the grid reads the border."""
    ij = np.floor((xy - local.origin) / local.resolution).astype(np.int64) + 1
    i = np.clip(ij[..., 0], 0, padded.shape[0] - 1)
    j = np.clip(ij[..., 1], 0, padded.shape[1] - 1)
    return padded[i, j]


def outline_cost(poses: np.ndarray, local: LocalMap, footprint: np.ndarray) -> np.ndarray:
    """(n,) the largest cell cost under the footprint's outline (sampled once per cell, like the Bresenham
    lines of CostmapModel::footprintCost) at poses (n, 3): >= LETHAL where it touches an obstacle or leaves
    the local costmap (footprintCost < 0)."""
    ring = (outline_points(footprint, local.resolution) / local.resolution).astype(np.float32)
    border = int(np.ceil(np.abs(ring).max())) + 2
    grid = _padded(local.cost, OFF_MAP, np.uint8, border)
    nx, ny = grid.shape
    # Centres in cells of the padded grid, held inside it: a centre off the costmap is illegal anyway, and its
    # outline then reads the border.
    cx = np.clip((poses[:, 0] - local.origin[0]) / local.resolution + border, border - 1, nx - border)
    cy = np.clip((poses[:, 1] - local.origin[1]) / local.resolution + border, border - 1, ny - border)
    c, s = np.cos(poses[:, 2]).astype(np.float32), np.sin(poses[:, 2]).astype(np.float32)
    return _outline_max(grid, cx.astype(np.float32), cy.astype(np.float32), c, s, np.ascontiguousarray(ring))


@numba.njit(cache=True, nogil=True)
def _outline_max(grid: np.ndarray, cx: np.ndarray, cy: np.ndarray, c: np.ndarray, s: np.ndarray,
                 ring: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled
    """Per pose k: the largest grid cell under the ring points rotated by (c, s)[k] about (cx, cy)[k] [cells],
    in float32 as numpy computed it (cx + c x - s y, cy + s x + c y, truncated: all > 0); the (n, m) index
    arrays numpy built cost ~1 ms a call, twice a cycle (tests/unit/test_dwa.py)."""
    out = np.zeros(cx.shape[0], np.uint8)
    for k in range(cx.shape[0]):
        best = np.uint8(0)
        for q in range(ring.shape[0]):
            i = int(cx[k] + c[k] * ring[q, 0] - s[k] * ring[q, 1])
            j = int(cy[k] + s[k] * ring[q, 0] + c[k] * ring[q, 1])
            best = max(best, grid[i, j])
        out[k] = best
    return out


def scale_weights(params: DWAParams, resolution: float) -> tuple[float, float, float]:
    """(pdist, gdist, occdist) weights as the planner applies them: meter_scoring multiplies the two distance
    weights by the resolution (TrajectoryPlanner::reconfigure), and occdist_scale too only with scale_occdist
    (the pre-Melodic reconfigure)."""
    k = resolution if params.meter_scoring else 1.0
    return params.pdist_scale * k, params.gdist_scale * k, params.occdist_scale * (k if params.scale_occdist else 1.0)


def score(r: Rollouts, local: LocalMap, params: DWAParams) -> np.ndarray:
    """Cost (k,) of each rollout, ILLEGAL or NO_PATH where it fails (module doc, step 3)."""
    k, m, _ = r.poses.shape
    valid = np.arange(m)[None, :] < r.count[:, None]
    centre_xy = r.poses[..., :2]
    centre = _lookup(_padded(local.cost, OFF_MAP, np.uint8), centre_xy, local)
    outline = np.zeros((k, m), dtype=np.uint8)
    outline[valid] = outline_cost(r.poses[valid], local, params.footprint)
    path = _lookup(_padded(local.path_dist, np.inf, float), centre_xy, local)
    goal = _lookup(_padded(local.goal_dist, np.inf, float), centre_xy, local)
    hit = valid & ((centre == OFF_MAP) | (outline >= LETHAL))
    lost = valid & ((path >= local.impossible) | (goal >= local.impossible))
    first_hit = np.where(hit.any(axis=1), hit.argmax(axis=1), m)
    first_lost = np.where(lost.any(axis=1), lost.argmax(axis=1), m)
    last = r.count - 1
    rows = np.arange(k)
    occ = np.where(valid, np.maximum(outline, centre), 0).max(axis=1).astype(float)
    pdist, gdist, occdist = scale_weights(params, local.resolution)
    with np.errstate(invalid="ignore"):
        cost = pdist * path[rows, last] + gdist * goal[rows, last] + occdist * occ
    cost = np.where(first_lost < m, NO_PATH, cost)
    return np.where((first_hit < m) & (first_hit <= first_lost), ILLEGAL, cost)


def velocity_window(vel: np.ndarray, goal_distance: float, params: DWAParams) -> tuple[float, float, float, float]:
    """(min_vx, max_vx, min_vtheta, max_vtheta) of the dynamic window (module doc, step 1)."""
    vx, vtheta = float(vel[0]), float(vel[1])
    cap = min(params.max_vel_x, goal_distance / params.sim_time)
    max_vx = max(min(cap, vx + params.acc_lim_x * params.sim_period), params.min_vel_x)
    min_vx = max(params.min_vel_x, vx - params.acc_lim_x * params.sim_period)
    max_w = min(params.max_vel_theta, vtheta + params.acc_lim_theta * params.sim_period)
    min_w = max(params.min_vel_theta, vtheta - params.acc_lim_theta * params.sim_period)
    return min_vx, max_vx, min_w, max_w


def forward_samples(window: tuple[float, float, float, float], params: DWAParams) -> tuple[np.ndarray, np.ndarray]:
    """(vx, vtheta) samples in createTrajectories' order: per speed, straight first, then the turn rates."""
    min_vx, max_vx, min_w, max_w = window
    dvx = (max_vx - min_vx) / max(params.vx_samples - 1, 1)
    dw = (max_w - min_w) / max(params.vtheta_samples - 1, 1)
    turns = np.concatenate([[0.0], min_w + dw * np.arange(params.vtheta_samples - 1)])
    speeds = min_vx + dvx * np.arange(params.vx_samples)
    return np.repeat(speeds, turns.size), np.tile(turns, speeds.size)


def rotation_samples(window: tuple[float, float, float, float], params: DWAParams) -> tuple[np.ndarray, np.ndarray]:
    """(vtheta as sampled, vtheta held to at least min_in_place_vel_theta) of the rotations in place."""
    _, _, min_w, max_w = window
    dw = (max_w - min_w) / max(params.vtheta_samples - 1, 1)
    raw = min_w + dw * np.arange(params.vtheta_samples)
    least = params.min_in_place_vel_theta
    limited = np.where(raw > 0, np.maximum(raw, least), np.minimum(raw, -least))
    return raw, limited


@dataclass
class OscillationState:
    """createTrajectories' flags: rotating / stuck per direction (left: vtheta > 0), where the robot last rotated,
    and the escape (back-up) mode with the pose it started from."""

    rotating_left: bool = False
    rotating_right: bool = False
    stuck_left: bool = False
    stuck_right: bool = False
    prev_xy: np.ndarray = field(default_factory=lambda: np.zeros(2))
    escaping: bool = False
    escape_pose: np.ndarray = field(default_factory=lambda: np.zeros(3))


class TrajectoryPlanner:
    """base_local_planner's TrajectoryPlanner (module doc); `find_best` once per control cycle."""

    def __init__(self, params: DWAParams) -> None:
        self.params = params
        self.state = OscillationState()

    def reset(self) -> None:
        self.state = OscillationState()

    def find_best(self, pose: np.ndarray, vel: np.ndarray, local: LocalMap, goal_distance: float) -> Choice:
        """The command for this cycle from pose (3,), velocity vel (2,), the local maps and the distance to
        the local plan's end [m]."""
        params, st = self.params, self.state
        window = velocity_window(vel, goal_distance, params)
        best = Choice(0.0, 0.0, ILLEGAL, "forward")
        if not st.escaping:
            vx, vtheta = forward_samples(window, params)
            costs = score(rollouts(pose, vel, vx, vtheta, params), local, params)
            legal = costs >= 0.0
            if legal.any():
                i = int(np.argmin(np.where(legal, costs, np.inf)))  # the first of equal costs, as the loop keeps
                best = Choice(float(vx[i]), float(vtheta[i]), float(costs[i]), "forward")
        best = self._rotation(pose, vel, local, window, best)
        if best.valid:
            self._after_legal(pose, best)
            return best
        return self._escape(pose, vel, local)

    def _rotation(self, pose: np.ndarray, vel: np.ndarray, local: LocalMap, window: tuple[float, float, float, float],
                  best: Choice) -> Choice:
        """The rotation in place that replaces `best` (step 4), or `best`."""
        params, st = self.params, self.state
        raw, limited = rotation_samples(window, params)
        r = rollouts(pose, vel, np.zeros_like(limited), limited, params)
        costs = score(r, local, params)
        dw = (window[3] - window[2]) / max(params.vtheta_samples - 1, 1)
        goal_pad = _padded(local.goal_dist, np.inf, float)
        heading_dist = math.inf
        for i in range(raw.size):
            if not (costs[i] >= 0.0 and (costs[i] <= best.cost or not best.valid) and abs(raw[i]) > dw):
                continue
            end = r.poses[i, r.count[i] - 1]
            ahead = end[:2] + params.heading_lookahead * np.array([math.cos(end[2]), math.sin(end[2])])
            if not _on_map(ahead, local):
                continue
            ahead_dist = float(_lookup(goal_pad, ahead, local))
            allowed = (raw[i] < 0 and not st.stuck_left) or (raw[i] > 0 and not st.stuck_right)
            if ahead_dist < heading_dist and allowed:
                best, heading_dist = Choice(0.0, float(limited[i]), float(costs[i]), "rotate"), ahead_dist
        return best

    def _after_legal(self, pose: np.ndarray, best: Choice) -> None:
        """Oscillation and escape bookkeeping after a legal choice."""
        st = self.state
        if not best.vx > 0.0:
            if best.vtheta < 0.0:
                st.stuck_right = st.stuck_right or st.rotating_right
                st.rotating_right = True
            elif best.vtheta > 0.0:
                st.stuck_left = st.stuck_left or st.rotating_left
                st.rotating_left = True
            st.prev_xy = pose[:2].copy()
        self._reset_flags(pose)

    def _reset_flags(self, pose: np.ndarray) -> None:
        params, st = self.params, self.state
        if np.linalg.norm(pose[:2] - st.prev_xy) > params.oscillation_reset_dist:
            st.rotating_left = st.rotating_right = st.stuck_left = st.stuck_right = False
        moved = np.linalg.norm(pose[:2] - st.escape_pose[:2]) > params.escape_reset_dist
        turned = abs(float(wrap_angle(pose[2] - st.escape_pose[2]))) > params.escape_reset_theta
        if moved or turned:
            st.escaping = False

    def _escape(self, pose: np.ndarray, vel: np.ndarray, local: LocalMap) -> Choice:
        """No legal rollout: back up at escape_vel (taken even where its footprint hits something)."""
        params, st = self.params, self.state
        cost = float(score(rollouts(pose, vel, np.array([params.escape_vel]), np.zeros(1), params), local, params)[0])
        if not st.escaping and cost > NO_PATH:  # only with a way to the goal
            st.escaping, st.escape_pose = True, np.asarray(pose, dtype=float).copy()
        self._reset_flags(pose)
        return Choice(params.escape_vel, 0.0, 1.0 if cost == ILLEGAL else cost, "escape")


def _on_map(xy: np.ndarray, local: LocalMap) -> bool:
    ij = np.floor((xy - local.origin) / local.resolution)
    return bool(0 <= ij[0] < local.cost.shape[0] and 0 <= ij[1] < local.cost.shape[1])
