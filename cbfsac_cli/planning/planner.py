"""The receding-horizon planner Pi on the SENSED map: r(t; t0) = Pi(x_t^0, x_g, X_O(t0)) (paper section IV).

Each replan: coarsen + inflate the sensed occupancy (unknown = free), 8-connected minimum-cost search with a soft
cost near obstacles, C2 smoothing, velocity profile under v_max, a_max, a_lat_max and omega_max, cut at T_r.
Replans at a fixed rate, and at once when the rest of the current trajectory runs into newly seen obstacles.
When the robot has not moved for stuck_time (a ZCBF holding it in front of a gap its safe set cannot pass), it
replans at once and from then on searches with stuck_inflation: the recovery move_base does by clearing costmaps,
here a route the barrier admits.
Like the paper's planner it is tuned for speed and may pass close to obstacles: safety is the controller's job.

Pure: numpy, scipy, skimage. The grid is any object with `occupied` (nx, ny) bool, `origin` (2,) [m] and
`resolution` [m] (geometry.occupancy.OccupancyGrid fits, and so does `GridView`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from cbfsac_cli.planning.search import SearchGrid, coarsen, nearest_free, search_grid_from_coarse, search_path
from cbfsac_cli.planning.smoothing import smooth_path, truncate_polyline
from cbfsac_cli.planning.trajectory import SpeedLimits, Trajectory, speed_profile, time_parametrise

#: Path sample spacing after smoothing [m] and trajectory sample period [s]: fine enough for 10 Hz control.
_DENSE_DS = 0.05
_SAMPLE_DT = 0.05
#: Time step of the collision check along the remaining trajectory [s].
_CHECK_DT = 0.1


class GridLike(Protocol):
    """The sensed map as the planner reads it (first index along x, second along y)."""

    @property
    def occupied(self) -> np.ndarray: ...

    @property
    def origin(self) -> np.ndarray: ...

    @property
    def resolution(self) -> float: ...


@dataclass(frozen=True)
class GridView:
    """Plain-array grid: occupied (nx, ny) bool, origin (2,) of the grid corner [m], resolution [m]."""

    occupied: np.ndarray
    origin: np.ndarray
    resolution: float


@dataclass(frozen=True)
class PlannerParams:
    """Planner settings.

    horizon_s: trajectory horizon T_r [s]. replan_hz: fixed replanning rate [Hz].
    inflation: obstacle inflation of the search [m] (about r_v). search_resolution: search cell [m].
    proximity_cost: extra search cost per metre at the inflation boundary [-]; proximity_band: distance over
    which it fades to 0 [m]. v_ref: cruise speed [m/s]; a_ref: tangential acceleration limit [m/s^2];
    a_lat_max: lateral acceleration limit [m/s^2]; omega_max: turn-rate limit [rad/s].
    collision_radius: the remaining trajectory is blocked when it comes closer than this to a sensed obstacle
    [m] (replan at once). stuck_time: the robot counts as stuck when it has stayed within stuck_distance [m] of
    one point for this long [s]; stuck_inflation: the inflation searched with from then on [m] (0: no recovery).
    """

    horizon_s: float
    replan_hz: float
    inflation: float
    search_resolution: float
    proximity_cost: float
    proximity_band: float
    v_ref: float
    a_ref: float
    a_lat_max: float
    omega_max: float
    collision_radius: float
    stuck_time: float
    stuck_distance: float
    stuck_inflation: float


@dataclass(frozen=True)
class PlanStatus:
    """What the last `update` did: replanned (bool), reason ("start", "rate", "blocked", "stuck" or ""),
    fallback (no path in the sensed map: straight line or last trajectory kept), start_moved (the robot was
    inside the inflated obstacles and the search started from the nearest free cell)."""

    replanned: bool
    reason: str
    fallback: bool
    start_moved: bool


class Planner:
    """Receding-horizon planner holding the current trajectory; `update` once per control cycle."""

    def __init__(self, params: PlannerParams, goal: np.ndarray) -> None:
        self.params = params
        self.goal = np.asarray(goal, dtype=float)
        self.trajectory: Trajectory | None = None
        self.status = PlanStatus(replanned=False, reason="", fallback=False, start_moved=False)
        self.replans = 0
        self.failures = 0
        self.recoveries = 0
        self._last_plan_t = -math.inf
        self._clean = False  # the current trajectory was collision-free against the map it was planned on
        self._limits = SpeedLimits(params.v_ref, params.a_ref, params.a_lat_max, params.omega_max)
        self._wide = False  # searching with stuck_inflation since the robot got stuck
        self._anchor: tuple[float, np.ndarray] | None = None  # (time, position) the robot has stayed near
        # Last search grid with the fine and coarse occupancy it came from: rebuilt only when they change.
        self._search_cache: tuple[tuple[object, ...], np.ndarray, np.ndarray, SearchGrid] | None = None

    def reset(self, goal: np.ndarray | None = None) -> None:
        """Forget the current trajectory (new episode); optionally a new goal (2,) [m]."""
        if goal is not None:
            self.goal = np.asarray(goal, dtype=float)
        self.trajectory, self._last_plan_t, self._clean = None, -math.inf, False
        self._search_cache = None
        self.replans = self.failures = 0
        self._wide, self._anchor = False, None
        self.recoveries = 0

    def update(self, state: np.ndarray, grid: GridLike, t: float) -> Trajectory:
        """The trajectory to track at time t [s] from state [x, y, theta, v]; replans when due."""
        stuck = self._just_stuck(np.asarray(state[:2], dtype=float), t)
        search = self._search_grid(grid)
        reason = "stuck" if stuck else self._replan_reason(search, t)
        if not reason:
            self.status = PlanStatus(False, "", self.status.fallback, False)
            assert self.trajectory is not None
            return self.trajectory
        self.trajectory, fallback, moved = self._plan(state, search, t)
        if fallback and self._wide:  # no route of the wider kind: the narrow one rather than none
            self.trajectory, fallback, moved = self._plan(state, self._search_grid(grid, wide=False), t)
        self._last_plan_t = t
        self._clean = not fallback and not self._blocked(self.trajectory, search, t)
        self.replans += 1
        self.failures += int(fallback)
        self.status = PlanStatus(True, reason, fallback, moved)
        return self.trajectory

    # ------------------------------------------------------------------------------------------ steps

    def _just_stuck(self, xy: np.ndarray, t: float) -> bool:
        """Whether the robot has just been found stuck (once per episode: the planner then stays wide)."""
        params = self.params
        if self._wide or params.stuck_inflation <= params.inflation:
            return False
        if self._anchor is None or np.linalg.norm(xy - self._anchor[1]) > params.stuck_distance:
            self._anchor = (t, xy.copy())
            return False
        if t - self._anchor[0] < params.stuck_time:
            return False
        self._wide, self.recoveries = True, self.recoveries + 1
        return True

    def _search_grid(self, grid: GridLike, wide: bool | None = None) -> SearchGrid:
        """The coarse inflated search grid of `grid`; the last one again while the occupancy is unchanged (at rest,
        or new hits that fall in already occupied coarse cells), which gives the same grid as a rebuild.
        wide: search with stuck_inflation (default: since the robot got stuck)."""
        params = self.params
        wide = self._wide if wide is None else wide
        inflation = params.stuck_inflation if wide else params.inflation
        occupied = np.asarray(grid.occupied, dtype=bool)
        origin = np.asarray(grid.origin, dtype=float)
        resolution = float(grid.resolution)
        key = (occupied.shape, resolution, inflation, *origin.tolist())
        cache = self._search_cache
        if cache is not None and cache[0] == key and np.array_equal(cache[1], occupied):
            return cache[3]
        factor = max(1, int(round(params.search_resolution / resolution)))
        coarse = coarsen(occupied, factor)
        if cache is not None and cache[0] == key and np.array_equal(cache[2], coarse):
            search = cache[3]
        else:
            search = search_grid_from_coarse(coarse, origin, resolution * factor, inflation, params.proximity_cost,
                                             params.proximity_band)
        self._search_cache = (key, occupied.copy(), coarse, search)
        return search

    def _replan_reason(self, search: SearchGrid, t: float) -> str:
        if self.trajectory is None:
            return "start"
        if t - self._last_plan_t >= 1.0 / self.params.replan_hz - 1e-9:
            return "rate"
        if self._clean and self._blocked(self.trajectory, search, t):
            return "blocked"
        return ""

    def _blocked(self, traj: Trajectory, search: SearchGrid, t: float) -> bool:
        """Whether the rest of traj (from t) passes closer than collision_radius to a sensed obstacle."""
        if t >= traj.t_final:
            return False
        times = np.append(np.arange(t, traj.t_final, _CHECK_DT), traj.t_final)
        points = traj.positions_at(times)
        ij = np.floor((points - search.origin) / search.resolution).astype(int)
        nx, ny = search.clearance.shape
        inside = (ij[:, 0] >= 0) & (ij[:, 0] < nx) & (ij[:, 1] >= 0) & (ij[:, 1] < ny)
        clearance = search.clearance[ij[inside, 0], ij[inside, 1]]
        return bool(np.any(clearance < self.params.collision_radius))

    def _plan(self, state: np.ndarray, search: SearchGrid, t: float) -> tuple[Trajectory, bool, bool]:
        """(trajectory, fallback, start_moved) from a fresh search."""
        xy = np.asarray(state[:2], dtype=float)
        start_cell = search.to_cell(xy)
        start = nearest_free(search, start_cell)
        goal_cell = search.to_cell(self.goal)
        goal = nearest_free(search, goal_cell)
        cells = None if start is None or goal is None else search_path(search, start, goal)
        if cells is None:
            return self._fallback(state, t), True, start != start_cell
        points = self._waypoints(xy, search, cells, goal_cell == goal)
        points, cut = truncate_polyline(points, self._reach())
        return self._time_parametrise(points, state, t, search.resolution, cut), False, start != start_cell

    def _reach(self) -> float:
        """Path length [m] a trajectory can use within T_r, plus a braking distance and 1 m of margin."""
        params = self.params
        return params.v_ref * params.horizon_s + params.v_ref**2 / (2.0 * params.a_ref) + 1.0

    def _waypoints(self, xy: np.ndarray, search: SearchGrid, cells: np.ndarray, goal_free: bool) -> np.ndarray:
        """Robot position, the path's cell centres, then the goal itself.

        The robot's own cell centre is dropped (the path starts at the robot); a start moved out of the inflated
        obstacles keeps its free cell. The goal replaces its cell's centre, or follows it when the goal lies
        beyond the map (its cell is then the projection onto the map's edge).
        """
        centres = search.centres(cells)
        body = centres[1:] if search.to_cell(xy) == tuple(cells[0]) else centres
        if goal_free and body.size:
            inside = np.linalg.norm(body[-1] - self.goal) <= search.resolution
            body = np.vstack([body[:-1] if inside else body, self.goal])
        return np.vstack([xy, body]) if body.size else np.vstack([xy, self.goal if goal_free else xy])

    def _time_parametrise(
        self, points: np.ndarray, state: np.ndarray, t: float, cell: float, cut: bool
    ) -> Trajectory:
        path = smooth_path(points, spacing=cell, tolerance=0.5 * cell, sample_ds=_DENSE_DS)
        # Speed along the path's first tangent; the Jackal does not reverse. A cut path need not stop at its end.
        v0 = max(0.0, float(state[3]) * math.cos(float(state[2]) - float(path.heading[0])))
        v = speed_profile(path.s, path.kappa, v0, self.params.v_ref if cut else 0.0, self._limits)
        return time_parametrise(t, path.points, path.s, path.heading, v, self.params.horizon_s, _SAMPLE_DT)

    def _fallback(self, state: np.ndarray, t: float) -> Trajectory:
        """The last trajectory if it still reaches past t, else the straight line to the goal; flagged."""
        old = self.trajectory
        if old is not None and old.t_final > t:
            return old.flagged()
        line = np.array([state[:2], self.goal], dtype=float)
        path = smooth_path(line, spacing=_DENSE_DS * 2, tolerance=0.0, sample_ds=_DENSE_DS)
        v0 = max(0.0, float(state[3]) * math.cos(float(state[2]) - float(path.heading[0])))
        v = speed_profile(path.s, path.kappa, v0, 0.0, self._limits)
        return time_parametrise(t, path.points, path.s, path.heading, v, self.params.horizon_s, _SAMPLE_DT, True)
