"""ESDF of the sensed map: d_o(x, y), grad d_o and its Hessian at any continuous point (DistanceField).

Grid values. At the centre of a free cell, d_o = (distance to the nearest OCCUPIED cell centre) - res/4; at
occupied cells d_o = -res/4 (inside depth is not resolved: the robot's centre is never there without a
collision). Why res/4: a sensed surface point lies anywhere in its hit cell, and the nearest of several
hit-cell centres is on average a little closer than the surface. Measured on sensed maps of BARN cylinders
(points 0.2-1.5 m away): with no offset the error is -0.5..-1.6 cm on average, -3..+6 cm at worst (the +
side from cylinder backs the LiDAR never saw); with res/2 (zero level on the cell faces) -3..-4 cm on
average, -5.7 cm at worst; with res/4, -1.7..-3.4 cm on average (slightly conservative) and within one
cell (5 cm) at worst. tests/unit/test_esdf.py keeps it under one cell. Values saturate at `max_distance`.

Unknown space counts as FREE (optimistic, like the planner): the 90-degree blind sector behind the robot
would otherwise put an obstacle at the robot's back at every start and make h(x) < 0 before it moves;
everything ahead is seen out to 30 m long before the robot gets there.

Whole map, updated incrementally. The reference is the exact Euclidean distance transform of the occupied
cells (geometry/esdf_kernels.py, equal to scipy's distance_transform_edt: esdf_from_occupied); the runtime keeps the
same values over the whole map with IncrementalEsdf, which touches only the cells a scan's changes can affect
(bench/sim.py: 0.26 ms median a cycle instead of ~2 ms for the whole map's transform). Beyond the map the field is
extended by its edge values.

Interpolation: Catmull-Rom bicubic over the 4 x 4 nearest grid values. It passes through the grid values,
reproduces linear fields exactly (a straight wall has grad d_o of unit length), is C1 (grad d_o continuous,
as the ZCBF h(x) needs), and grad / Hessian are the exact derivatives of the interpolant (the Hessian jumps
across cell boundaries).

Pure: numpy and geometry/esdf_kernels.py (numba) only. Units: metres.
"""

from __future__ import annotations

import math

import numpy as np

from cbfsac_cli.geometry.esdf_kernels import (
    clear_sourced,
    distance_to_occupied,
    gather_stencil,
    stamp_discs,
    stamp_reach,
)
from cbfsac_cli.geometry.field import FieldSample

#: Offset from occupied cell centres to the modelled surface [cells] (see module doc).
SURFACE_OFFSET_CELLS: float = 0.25


def _value_weights(t: np.ndarray) -> np.ndarray:
    """Catmull-Rom weights of the 4 neighbours for fractions t (n,): (n, 4) (no derivatives: `distance` needs none)."""
    t2, t3 = t * t, t * t * t
    return 0.5 * np.stack([-t3 + 2 * t2 - t, 3 * t3 - 5 * t2 + 2, -3 * t3 + 4 * t2 + t, t3 - t2], axis=1)


def _catmull_rom_basis() -> np.ndarray:
    """(4, 12): [1, t, t^2, t^3] @ this = the 4 neighbours' Catmull-Rom weights, then their 1st, 2nd derivatives."""
    c = 0.5 * np.array([[0.0, 2.0, 0.0, 0.0], [-1.0, 0.0, 1.0, 0.0], [2.0, -5.0, 4.0, -1.0], [-1.0, 3.0, -3.0, 1.0]])
    d1, d2 = np.zeros_like(c), np.zeros_like(c)
    for p in range(1, 4):
        d1[p - 1] = p * c[p]
    for p in range(2, 4):
        d2[p - 2] = p * (p - 1) * c[p]
    return np.concatenate([c, d1, d2], axis=1)


_BASIS = _catmull_rom_basis()
# Where grad d_o and its Hessian sit in the (derivative along x, derivative along y) product matrix.
_GRAD_I, _GRAD_J = np.array([1, 0]), np.array([0, 1])
_HESS_I, _HESS_J = np.array([[2, 1], [1, 0]]), np.array([[0, 1], [1, 2]])
_POWERS = np.arange(4.0)


def _weights_with_derivatives(t: np.ndarray) -> np.ndarray:
    """(n, 3, 4): Catmull-Rom weights of the 4 neighbours for fractions t (n,), then their 1st and 2nd derivatives."""
    return (t[:, None] ** _POWERS @ _BASIS).reshape(-1, 3, 4)


def _scalar_weights(t: float) -> tuple[list[float], list[float], list[float]]:
    """Catmull-Rom weights of the 4 neighbours for one fraction t, with 1st and 2nd derivatives, on floats
    (the weights by the same expressions as _value_weights, so the same values)."""
    t2, t3 = t * t, t * t * t
    w = [0.5 * (-t3 + 2 * t2 - t), 0.5 * (3 * t3 - 5 * t2 + 2), 0.5 * (-3 * t3 + 4 * t2 + t), 0.5 * (t3 - t2)]
    dw = [0.5 * (-3 * t2 + 4 * t - 1), 0.5 * (9 * t2 - 10 * t), 0.5 * (-9 * t2 + 8 * t + 1), 0.5 * (3 * t2 - 2 * t)]
    ddw = [0.5 * (-6 * t + 4), 0.5 * (18 * t - 10), 0.5 * (-18 * t + 8), 0.5 * (6 * t - 2)]
    return w, dw, ddw


class Esdf:
    """d_o sampled at cell centres: values (nx, ny) [m], cell (0, 0)'s lower-left corner at `origin` [m]."""

    def __init__(self, values: np.ndarray, origin: np.ndarray, resolution: float) -> None:
        self.values = np.asarray(values, dtype=float)
        self.origin = np.asarray(origin, dtype=float)
        self.resolution = float(resolution)

    def _stencil(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """4 x 4 neighbour values (n, 4, 4) and fractional offsets tx, ty (n,) of points xy (n, 2): one compiled
        gather (esdf_kernels.gather_stencil; numpy's index arrays cost ~20 us a query, several queries a cycle)."""
        xy = np.ascontiguousarray(np.asarray(xy, dtype=float).reshape(-1, 2))
        return gather_stencil(self.values, float(self.origin[0]), float(self.origin[1]), self.resolution, xy)

    def distance(self, xy: np.ndarray) -> np.ndarray:
        """d_o at points xy (n, 2) [m] -> (n,) [m]."""
        patch, tx, ty = self._stencil(xy)
        return np.einsum("ni,nij,nj->n", _value_weights(tx), patch, _value_weights(ty))

    def sample(self, x: float, y: float) -> FieldSample:
        """d_o [m], grad d_o [-] and Hessian [1/m] at (x, y) [m].

        The same arithmetic as `distance` (stencil, Catmull-Rom weights), done on plain floats: one point costs
        ~20 us instead of ~300 us of numpy calls on 1-element arrays (the MPC asks ~18 per cycle). The weight
        vectors are then contracted with the patch by the same numpy products as before, so values are unchanged.
        """
        nx, ny = self.values.shape
        res = self.resolution
        u = min(max((float(x) - float(self.origin[0])) / res - 0.5, 0.0), nx - 1.0)
        v = min(max((float(y) - float(self.origin[1])) / res - 0.5, 0.0), ny - 1.0)
        bi = max(min(math.floor(u), nx - 2), 0)
        bj = max(min(math.floor(v), ny - 2), 0)
        if 1 <= bi <= nx - 3 and 1 <= bj <= ny - 3:  # interior: a plain slice, copied contiguous like np.ix_ gives
            p = self.values[bi - 1:bi + 3, bj - 1:bj + 3].copy()
        else:
            rows = [min(max(bi + o, 0), nx - 1) for o in (-1, 0, 1, 2)]  # edge values repeat beyond the grid
            cols = [min(max(bj + o, 0), ny - 1) for o in (-1, 0, 1, 2)]
            p = self.values[np.ix_(rows, cols)]
        wx, dwx, ddwx = (np.array(w) for w in _scalar_weights(u - bi))
        wy, dwy, ddwy = (np.array(w) for w in _scalar_weights(v - bj))
        wxp, dwxp = wx @ p, dwx @ p
        d = float(wxp @ wy)
        grad = np.array([dwxp @ wy, wxp @ dwy]) / res
        dxy = dwxp @ dwy
        hess = np.array([[ddwx @ p @ wy, dxy], [dxy, wxp @ ddwy]]) / res**2
        return FieldSample(d=d, grad=grad, hess=hess)

    def samples(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """`sample` at many points xy (n, 2) [m] at once: d (n,) [m], grad (n, 2) [-], Hessian (n, 2, 2) [1/m].

        One stencil gather and two batched matrix products for all points: the MPC asks for every stage of its horizon.
        """
        patch, tx, ty = self._stencil(xy)
        # m[:, i, j] = (i-th derivative weights along x) . patch . (j-th along y): two batched matmuls, not einsums
        m = _weights_with_derivatives(tx) @ patch @ _weights_with_derivatives(ty).transpose(0, 2, 1)
        res = self.resolution
        d = m[:, 0, 0]
        grad = m[:, _GRAD_I, _GRAD_J] / res
        hess = m[:, _HESS_I, _HESS_J] / res**2
        return d, grad, hess


def esdf_from_occupied(occupied: np.ndarray, origin: np.ndarray, resolution: float,
                       max_distance: float) -> Esdf:
    """ESDF of a boolean occupancy window (nx, ny), cell (0, 0)'s corner at `origin` [m] (see module doc)."""
    occupied = np.asarray(occupied, dtype=bool)
    if occupied.any():
        centre_dist = distance_to_occupied(occupied) * resolution
        offset = SURFACE_OFFSET_CELLS * resolution
        values = np.where(occupied, -offset, centre_dist - offset)
    else:
        values = np.full(occupied.shape, max_distance)
    return Esdf(np.minimum(values, max_distance), origin, resolution)


class IncrementalEsdf:
    """The ESDF of a whole occupancy map, kept exact cycle by cycle from the cells that changed.

    A scan changes a handful of occupied cells (measured on PD episodes of the test worlds: ~5 new per
    cycle, a removal in ~30 % of cycles), so recomputing the distance transform (~2 ms for a BARN map) is
    mostly wasted. Per update:
      - a new occupied cell stamps its disc of radius max_distance: values = min(values, stamp), ~6 us;
      - a cell no longer occupied invalidates only the cells whose value came from it (value equal to the
        distance to it, within 1e-9 m); those are recomputed from the remaining occupied cells (the distance
        transform of their box);
      - more than `rebuild_cells` changes at once (the first scans) fall back to the full transform.
    The values equal esdf_from_occupied of the current map (tests/unit/test_esdf.py checks it on random
    change sequences), over the whole map: no window, no edge effects.

    update() returns an Esdf over the shared values array: the same object while the map did not change (so
    callers may keep per-field caches), a new one whenever it did. A returned field is valid until the next
    update (its values change in place).
    """

    def __init__(self, shape: tuple[int, int], origin: np.ndarray, resolution: float, max_distance: float,
                 rebuild_cells: int = 200) -> None:
        self.origin = np.asarray(origin, dtype=float)
        self.resolution = float(resolution)
        self.max_distance = float(max_distance)
        self.rebuild_cells = int(rebuild_cells)
        self.values = np.full(shape, self.max_distance)
        self._occupied = np.zeros(shape, dtype=bool)
        offset = SURFACE_OFFSET_CELLS * self.resolution
        self._radius = int(math.ceil((self.max_distance + offset) / self.resolution))
        k = np.arange(-self._radius, self._radius + 1, dtype=float)
        # The same arithmetic as esdf_from_occupied: sqrt of the integer square sum, times res, minus offset.
        centre_dist = np.sqrt(k[:, None] ** 2 + k[None, :] ** 2) * self.resolution
        self._stamp = np.minimum(centre_dist - offset, self.max_distance)
        self._reach = stamp_reach(self._stamp, self.max_distance)
        self._esdf = Esdf(self.values, self.origin, self.resolution)
        self.rebuilds = 0  # full transforms so far
        self.increments = 0  # incremental updates so far

    def update(self, occupied: np.ndarray) -> Esdf:
        """Bring the field up to date with the map's occupied cells (nx, ny) bool; returns it."""
        occupied = np.asarray(occupied, dtype=bool)
        changed = np.flatnonzero(occupied != self._occupied)  # flat indices: argwhere is ~20x slower
        if changed.shape[0] == 0:
            return self._esdf
        now = occupied.reshape(-1)[changed]
        added, removed = changed[now], changed[~now]
        if changed.shape[0] > self.rebuild_cells:
            full = esdf_from_occupied(occupied, self.origin, self.resolution, self.max_distance)
            np.copyto(self.values, full.values)
            self.rebuilds += 1
        else:
            if removed.shape[0]:
                self._clear(removed, occupied)
            stamp_discs(self.values, self._stamp, self._reach, added)
            self.increments += 1
        np.copyto(self._occupied, occupied)
        self._esdf = Esdf(self.values, self.origin, self.resolution)
        return self._esdf

    def _clear(self, removed: np.ndarray, occupied: np.ndarray) -> None:
        """Recompute the cells whose nearest occupied cell was one of `removed` (flat indices) from `occupied`."""
        clear_sourced(self.values, self._stamp, self._reach, removed, self._occupied, occupied, self.max_distance,
                      SURFACE_OFFSET_CELLS * self.resolution, self.resolution)
