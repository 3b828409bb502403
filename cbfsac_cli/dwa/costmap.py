"""move_base's costmaps on the SENSED map: the inflated cell costs, navfn's global plan and the path / goal
distance grids base_local_planner scores its rollouts with.

Cell costs as costmap_2d's inflation layer: LETHAL (254) on an occupied cell, INSCRIBED (253) where the distance
d between cell centres is <= the footprint's inscribed radius, 252 exp(-cost_scaling_factor (d - r_inscribed))
out to inflation_radius, FREE (0) beyond. Unknown cells are free (the sensed map's convention).

Global plan (navfn): minimum-cost 8-connected path on cell costs COST_NEUTRAL + COST_FACTOR * cost (cells of cost
>= INSCRIBED impassable), rooted at the goal so it is searched again only when the costmap changes; the robot's
own cell is passable whatever its cost (navfn clears it).

Local grids (base_local_planner MapGrid): 4-connected breadth-first distance [cells] from the plan's cells
(path distance) or from the local goal (goal distance) through cells below INSCRIBED; cells under the robot's
footprint are passable for the path distance only. Unreachable cells hold inf.

Grid convention as geometry/occupancy.py: cell (i, j) covers x in [x0 + i res, ...), y in [y0 + j res, ...).
Pure: numpy, numba, skimage.graph, geometry/esdf_kernels.py.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from skimage.graph import MCP_Geometric

from cbfsac_cli.control.interface import ScanPoints
from cbfsac_cli.geometry.esdf_kernels import distance_to_occupied

LETHAL = 254
INSCRIBED = 253
FREE = 0
#: navfn's cost of a free cell and its weight of the costmap cost (navfn.h COST_NEUTRAL, COST_FACTOR).
COST_NEUTRAL = 50.0
COST_FACTOR = 0.8


@dataclass(frozen=True)
class CostmapParams:
    """footprint: (k, 2) polygon in the robot frame (x forward) with footprint_padding applied [m];
    inflation_radius [m]; cost_scaling_factor [1/m]; obstacle_range: the obstacle layer marks returns this close
    to the sensor, and cells a recovery cleared come back this close to the robot (the sensor marks them again)
    [m]; local_size: side of the rolling local costmap [m]."""

    footprint: np.ndarray
    inflation_radius: float
    cost_scaling_factor: float
    obstacle_range: float
    local_size: float


def padded_footprint(length: float, width: float, padding: float) -> np.ndarray:
    """The rectangle length x width [m] centred on the robot, each corner pushed out by `padding` in x and y
    (costmap_2d padFootprint): (4, 2) [m], counter-clockwise from the front left."""
    hx, hy = 0.5 * length + padding, 0.5 * width + padding
    return np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])


def inscribed_radius(polygon: np.ndarray) -> float:
    """Least distance [m] from the origin to the polygon's edges."""
    a, b = polygon, np.roll(polygon, -1, axis=0)
    edge = b - a
    t = np.clip(np.einsum("ij,ij->i", -a, edge) / np.einsum("ij,ij->i", edge, edge), 0.0, 1.0)
    return float(np.linalg.norm(a + t[:, None] * edge, axis=1).min())


def circumscribed_radius(polygon: np.ndarray) -> float:
    """Largest distance [m] from the origin to a vertex."""
    return float(np.linalg.norm(polygon, axis=1).max())


def inflate(occupied: np.ndarray, resolution: float, params: CostmapParams) -> np.ndarray:
    """Cell costs (nx, ny) uint8 of an occupancy grid (costmap_2d's inflation layer, module doc)."""
    occupied = np.asarray(occupied, dtype=bool)
    if not occupied.any():
        return np.zeros(occupied.shape, dtype=np.uint8)
    cells = distance_to_occupied(occupied)  # scipy's distance_transform_edt(~occupied) bit for bit, ~4x faster
    d = cells * resolution
    r_in = inscribed_radius(params.footprint)
    reach = math.ceil(params.inflation_radius / resolution - 1e-9)  # costmap_2d's cell_inflation_radius
    decay = np.floor((INSCRIBED - 1) * np.exp(-params.cost_scaling_factor * (d - r_in)))
    cost = np.where(cells <= reach + 1e-9, decay, FREE)
    cost = np.where(d <= r_in + 1e-9, INSCRIBED, cost)
    return np.where(occupied, LETHAL, cost).astype(np.uint8)


def cell_of(xy: np.ndarray, origin: np.ndarray, resolution: float) -> tuple[int, int]:
    """Cell (i, j) holding the point xy (2,) [m] (not clamped)."""
    ij = np.floor((np.asarray(xy, dtype=float) - origin) / resolution).astype(int)
    return int(ij[0]), int(ij[1])


class GlobalPlanner:
    """navfn on the inflated costmap: the cost-to-goal of every cell, searched again when the costs change."""

    def __init__(self) -> None:
        self._key: tuple[tuple[int, int], bytes] | None = None
        self._mcp: MCP_Geometric | None = None
        self._to_goal = np.zeros((0, 0))

    def plan(self, cost: np.ndarray, start: tuple[int, int], goal: tuple[int, int]) -> np.ndarray | None:
        """Cells (n, 2) from `start` to `goal`, or None when the goal cannot be reached."""
        nx, ny = cost.shape
        if not (0 <= goal[0] < nx and 0 <= goal[1] < ny and 0 <= start[0] < nx and 0 <= start[1] < ny):
            return None
        key = (goal, cost.tobytes())
        if key != self._key:
            weights = np.where(cost >= INSCRIBED, np.inf, 1.0 + (COST_FACTOR / COST_NEUTRAL) * cost)
            if not np.isfinite(weights[goal]):
                self._key, self._mcp = key, None
                return None
            self._mcp = MCP_Geometric(weights, fully_connected=True)
            self._to_goal, _ = self._mcp.find_costs([goal])
            self._key = key
        if self._mcp is None:
            return None
        first = self._first_step(start)
        if first is None:
            return None
        back = np.asarray(self._mcp.traceback(first), dtype=int)[::-1]
        return back if first == start else np.vstack([np.array(start)[None, :], back])

    def _first_step(self, start: tuple[int, int]) -> tuple[int, int] | None:
        """`start` when it reaches the goal; else (its cost cleared, as navfn does) its best 8-neighbour."""
        if np.isfinite(self._to_goal[start]):
            return start
        nx, ny = self._to_goal.shape
        best, best_cost = None, np.inf
        for di in (-1, 0, 1):
            for dj in (-1, 0, 1):
                i, j = start[0] + di, start[1] + dj
                if (di or dj) and 0 <= i < nx and 0 <= j < ny and self._to_goal[i, j] < best_cost:
                    best, best_cost = (i, j), float(self._to_goal[i, j])
        return best


def breadth_first_distance(passable: np.ndarray, sources: np.ndarray) -> np.ndarray:
    """4-connected step count (nx, ny) [cells] from the nearest of `sources` (n, 2) through `passable` cells
    (the sources count as passable); inf where unreachable. A compiled breadth-first search: the same counts as
    skimage's MCP with unit costs (tests/unit/test_costmap.py), which took ~3.5 ms a call, twice a DWA cycle."""
    passable = np.ascontiguousarray(passable, dtype=np.bool_)
    sources = np.asarray(sources, dtype=np.int64).reshape(-1, 2)
    nx, ny = passable.shape
    if sources.size and (sources.min() < 0 or (sources[:, 0] >= nx).any() or (sources[:, 1] >= ny).any()):
        raise ValueError(f"sources outside the {nx} x {ny} grid")
    return _breadth_first_steps(passable, np.ascontiguousarray(sources[:, 0]), np.ascontiguousarray(sources[:, 1]))


@numba.njit(cache=True, nogil=True)
def _breadth_first_steps(passable: np.ndarray, si: np.ndarray,
                         sj: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled
    nx, ny = passable.shape
    steps = np.full((nx, ny), np.inf)
    queue = np.empty(nx * ny, np.int64)  # each cell enters once, when first reached
    tail = 0
    for k in range(si.shape[0]):
        if steps[si[k], sj[k]] != 0.0:
            steps[si[k], sj[k]] = 0.0
            queue[tail] = si[k] * ny + sj[k]
            tail += 1
    head = 0
    while head < tail:
        i, j = queue[head] // ny, queue[head] % ny
        head += 1
        d = steps[i, j] + 1.0
        for ni, nj in ((i - 1, j), (i + 1, j), (i, j - 1), (i, j + 1)):
            if 0 <= ni < nx and 0 <= nj < ny and passable[ni, nj] and steps[ni, nj] == np.inf:
                steps[ni, nj] = d
                queue[tail] = ni * ny + nj
                tail += 1
    return steps


def footprint_cells(pose: np.ndarray, footprint: np.ndarray, origin: np.ndarray, resolution: float,
                    shape: tuple[int, int]) -> np.ndarray:
    """Cells (n, 2) covered by the footprint polygon at pose (x, y, theta) [m, m, rad], clipped to the grid."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    world = pose[:2] + footprint @ np.array([[c, s], [-s, c]])
    lo = np.floor((world.min(axis=0) - origin) / resolution).astype(int)
    hi = np.floor((world.max(axis=0) - origin) / resolution).astype(int)
    lo, hi = np.maximum(lo, 0), np.minimum(hi, np.array(shape) - 1)
    if np.any(hi < lo):
        return np.zeros((0, 2), dtype=int)
    ii, jj = np.meshgrid(np.arange(lo[0], hi[0] + 1), np.arange(lo[1], hi[1] + 1), indexing="ij")
    cells = np.column_stack([ii.ravel(), jj.ravel()])
    centres = origin + (cells + 0.5) * resolution
    local = (centres - pose[:2]) @ np.array([[c, -s], [s, c]])  # into the robot frame
    return cells[_inside_convex(local, footprint)]


def _inside_convex(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """(n,) bool: points (n, 2) inside (or on) the counter-clockwise convex polygon (k, 2)."""
    a, b = polygon, np.roll(polygon, -1, axis=0)
    cross = (b[:, 0] - a[:, 0])[None, :] * (points[:, 1:2] - a[:, 1][None, :]) - (
        (b[:, 1] - a[:, 1])[None, :] * (points[:, 0:1] - a[:, 0][None, :]))
    return np.all(cross >= -1e-12, axis=1)


def clear_outside(occupied: np.ndarray, cleared: np.ndarray, xy: np.ndarray, side: float, origin: np.ndarray,
                  resolution: float) -> np.ndarray:
    """ClearCostmapRecovery: `cleared` with every occupied cell outside the axis-aligned square of `side` [m]
    centred on xy (2,) [m] added (those obstacles are forgotten until sensed again)."""
    return cleared | (occupied & ~kept_square(occupied.shape, xy, side, origin, resolution))


def kept_square(shape: tuple[int, int], xy: np.ndarray, side: float, origin: np.ndarray,
                resolution: float) -> np.ndarray:
    """(nx, ny) bool: the cells a ClearCostmapRecovery keeps, those of the axis-aligned square of `side` [m]
    centred on xy (2,) [m]."""
    lo = np.floor((np.asarray(xy) - 0.5 * side - origin) / resolution).astype(int)
    hi = np.floor((np.asarray(xy) + 0.5 * side - origin) / resolution).astype(int)
    keep = np.zeros(shape, dtype=bool)
    keep[max(lo[0], 0):max(hi[0] + 1, 0), max(lo[1], 0):max(hi[1] + 1, 0)] = True
    return keep


def within(shape: tuple[int, int], xy: np.ndarray, radius: float, origin: np.ndarray,
           resolution: float) -> np.ndarray:
    """(nx, ny) bool: cells whose centre lies within `radius` [m] of xy (2,) [m]."""
    x = origin[0] + (np.arange(shape[0]) + 0.5) * resolution - xy[0]
    y = origin[1] + (np.arange(shape[1]) + 0.5) * resolution - xy[1]
    return x[:, None] ** 2 + y[None, :] ** 2 <= radius * radius


class ObstacleLayer:
    """costmap_2d's ObstacleLayer fed by one LaserScan source, on a grid of `shape` cells from `origin` [m]:
    binary LETHAL / free cells, updated per scan (ObstacleLayer::updateBounds, then updateCosts):

    1. clearing: from the sensor's cell, a Bresenham line (costmap_2d raytraceLine) toward every end point,
       clipped to the grid and to raytrace_range [m] (ceil(range / resolution) cells), frees every cell it
       visits, the end cell included;
    2. marking: the cell of every end point closer than obstacle_range [m] to the sensor becomes LETHAL;
    3. footprint clearing (footprint_clearing_enabled, on by default): the cells under the robot's footprint
       are freed.
    A cell keeps its state until a later scan changes it: obstacles farther than obstacle_range are never
    marked and are freed by the beams that end on them within raytrace_range."""

    def __init__(self, shape: tuple[int, int], origin: np.ndarray, resolution: float, obstacle_range: float,
                 raytrace_range: float) -> None:
        self.lethal = np.zeros(shape, dtype=bool)
        self.origin = np.asarray(origin, dtype=float)
        self.resolution = float(resolution)
        self.obstacle_range = float(obstacle_range)
        self.raytrace_cells = int(math.ceil(max(raytrace_range, 0.0) / resolution))

    def update(self, scan: ScanPoints, pose: np.ndarray, footprint: np.ndarray) -> np.ndarray:
        """Fuse one scan with the robot at pose (x, y, theta) and its footprint (k, 2) [m]; the LETHAL cells."""
        points = np.asarray(scan.points, dtype=float).reshape(-1, 2)
        sensor = np.asarray(scan.origin, dtype=float)
        if points.size:
            self._clear(sensor, points)
            near = np.sum((points - sensor) ** 2, axis=1) < self.obstacle_range ** 2
            ij = np.floor((points[near] - self.origin) / self.resolution).astype(np.int64)
            inside = np.all((ij >= 0) & (ij < np.array(self.lethal.shape)), axis=1)
            self.lethal[ij[inside, 0], ij[inside, 1]] = True
        under = footprint_cells(pose, footprint, self.origin, self.resolution, self.lethal.shape)
        self.lethal[under[:, 0], under[:, 1]] = False
        return self.lethal

    def clear_outside(self, xy: np.ndarray, side: float) -> None:
        """ClearCostmapRecovery on this layer: forget every obstacle outside the square of `side` [m] on xy."""
        self.lethal &= kept_square(self.lethal.shape, xy, side, self.origin, self.resolution)

    def _clear(self, sensor: np.ndarray, points: np.ndarray) -> None:
        """Step 1 of the class doc, every beam at once."""
        nx, ny = self.lethal.shape
        start = np.floor((sensor - self.origin) / self.resolution).astype(np.int64)
        if not (0 <= start[0] < nx and 0 <= start[1] < ny):
            return  # the sensor is off the map: ROS cannot raytrace for it either
        end = np.floor((self._clip_to_map(sensor, points) - self.origin) / self.resolution).astype(np.int64)
        end = np.clip(end, 0, np.array([nx - 1, ny - 1]))
        d = end - start
        x_major = np.abs(d[:, 0]) >= np.abs(d[:, 1])
        major = np.where(x_major, np.abs(d[:, 0]), np.abs(d[:, 1]))
        minor = np.where(x_major, np.abs(d[:, 1]), np.abs(d[:, 0]))
        dist = np.hypot(d[:, 0], d[:, 1])
        scale = np.where(dist > 0.0, np.minimum(1.0, self.raytrace_cells / np.maximum(dist, 1e-12)), 1.0)
        steps = np.minimum((scale * major).astype(np.int64), major)  # bresenham2D's end, then one more cell
        i = np.arange(int(steps.max()) + 1)[None, :]
        along = i * np.sign(np.where(x_major, d[:, 0], d[:, 1]))[:, None]
        across = ((major // 2)[:, None] + i * minor[:, None]) // np.maximum(major, 1)[:, None]
        across = across * np.sign(np.where(x_major, d[:, 1], d[:, 0]))[:, None]
        cx = start[0] + np.where(x_major[:, None], along, across)
        cy = start[1] + np.where(x_major[:, None], across, along)
        visit = i <= steps[:, None]
        self.lethal[cx[visit], cy[visit]] = False

    def _clip_to_map(self, sensor: np.ndarray, points: np.ndarray) -> np.ndarray:
        """End points moved back along their beams onto the grid (raytraceFreespace's scaling)."""
        lo = self.origin
        hi = self.origin + np.array(self.lethal.shape) * self.resolution - 1e-3
        v = points - sensor
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.ones(len(points))
            for axis in (0, 1):
                t = np.where(points[:, axis] < lo[axis], np.minimum(t, (lo[axis] - sensor[axis]) / v[:, axis]), t)
                t = np.where(points[:, axis] > hi[axis], np.minimum(t, (hi[axis] - sensor[axis]) / v[:, axis]), t)
        return sensor + np.clip(t, 0.0, 1.0)[:, None] * v
