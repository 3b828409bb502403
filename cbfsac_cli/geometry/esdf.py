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

Window. The distance transform (scipy.ndimage.distance_transform_edt, exact Euclidean) is computed on a
square window of the grid around the robot, to keep a cycle at ~1 ms. A value is exact wherever its nearest
occupied cell lies inside the window, which holds for every point at least `max_distance` inside the
window's edge; outside the window the field is extended by its edge values.

Caching: LocalEsdfCache hands back the previous Esdf when the window and the occupied cells inside it are
the same as last cycle (a robot at rest, or a map that did not change), the same values without the ~1 ms
distance transform.

Interpolation: Catmull-Rom bicubic over the 4 x 4 nearest grid values. It passes through the grid values,
reproduces linear fields exactly (a straight wall has grad d_o of unit length), is C1 (grad d_o continuous,
as the ZCBF h(x) needs), and grad / Hessian are the exact derivatives of the interpolant (the Hessian jumps
across cell boundaries).

Pure: numpy and scipy.ndimage only. Units: metres.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from scipy.ndimage import distance_transform_edt

from cbfsac_cli.geometry.field import FieldSample

#: Offset from occupied cell centres to the modelled surface [cells] (see module doc).
SURFACE_OFFSET_CELLS: float = 0.25


def _value_weights(t: np.ndarray) -> np.ndarray:
    """Catmull-Rom weights of the 4 neighbours for fractions t (n,): (n, 4) (no derivatives: `distance` needs none)."""
    t2, t3 = t * t, t * t * t
    return 0.5 * np.stack([-t3 + 2 * t2 - t, 3 * t3 - 5 * t2 + 2, -3 * t3 + 4 * t2 + t, t3 - t2], axis=1)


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
        self._blocks: np.ndarray | None = None  # 4 x 4 neighbourhoods as a strided view, built on first use

    def _block_view(self) -> np.ndarray:
        """(nx, ny, 4, 4) view: [i, j] = values at rows i-1..i+2, columns j-1..j+2, edge values repeated.

        Gathering whole 4 x 4 blocks by base cell is ~2x faster than indexing 16 clipped (row, column) pairs, and
        the edge padding reproduces the clipping exactly (base cells stay within 0..n-2).
        """
        if self._blocks is None:
            padded = np.pad(self.values, ((1, 2), (1, 2)), mode="edge")
            self._blocks = sliding_window_view(padded, (4, 4))
        return self._blocks

    def _stencil(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """4 x 4 neighbour values (n, 4, 4) and fractional offsets tx, ty (n,) of points xy (n, 2)."""
        nx, ny = self.values.shape
        u = (np.asarray(xy, dtype=float).reshape(-1, 2) - self.origin) / self.resolution - 0.5
        u[:, 0] = np.clip(u[:, 0], 0.0, nx - 1.0)
        u[:, 1] = np.clip(u[:, 1], 0.0, ny - 1.0)
        base = np.minimum(np.floor(u).astype(np.int64), np.array([nx - 2, ny - 2]))
        base = np.maximum(base, 0)
        frac = u - base
        patch = self._block_view()[base[:, 0], base[:, 1]]  # edge values repeat beyond the grid
        return patch, frac[:, 0], frac[:, 1]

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


def esdf_from_occupied(occupied: np.ndarray, origin: np.ndarray, resolution: float,
                       max_distance: float) -> Esdf:
    """ESDF of a boolean occupancy window (nx, ny), cell (0, 0)'s corner at `origin` [m] (see module doc)."""
    occupied = np.asarray(occupied, dtype=bool)
    if occupied.any():
        centre_dist = distance_transform_edt(~occupied) * resolution
        offset = SURFACE_OFFSET_CELLS * resolution
        values = np.where(occupied, -offset, centre_dist - offset)
    else:
        values = np.full(occupied.shape, max_distance)
    return Esdf(np.minimum(values, max_distance), origin, resolution)


def window_slices(shape: tuple[int, int], origin: np.ndarray, resolution: float, centre: np.ndarray,
                  half_window: float) -> tuple[slice, slice]:
    """Index slices of the square window of half-side `half_window` [m] around `centre` [m], clipped."""
    lo = np.floor((np.asarray(centre) - half_window - origin) / resolution).astype(int)
    hi = np.ceil((np.asarray(centre) + half_window - origin) / resolution).astype(int)
    lo = np.clip(lo, 0, np.array(shape) - 1)
    hi = np.clip(hi, lo + 1, np.array(shape))
    return slice(int(lo[0]), int(hi[0])), slice(int(lo[1]), int(hi[1]))


def local_esdf(occupied: np.ndarray, origin: np.ndarray, resolution: float, centre: np.ndarray,
               half_window: float, max_distance: float) -> Esdf:
    """ESDF over the window of half-side `half_window` [m] around `centre` [m] of a map (see module doc)."""
    si, sj = window_slices(occupied.shape, origin, resolution, centre, half_window)
    window_origin = np.asarray(origin, dtype=float) + np.array([si.start, sj.start]) * resolution
    return esdf_from_occupied(occupied[si, sj], window_origin, resolution, max_distance)


class LocalEsdfCache:
    """local_esdf with a one-entry memo for one map and one window size (half_window, max_distance [m]).

    The Esdf of a window depends only on the window's cells and its occupied values, so when both equal last
    call's, the same Esdf object comes back (read-only by contract: callers only sample it).
    """

    def __init__(self, half_window: float, max_distance: float) -> None:
        self.half_window = float(half_window)
        self.max_distance = float(max_distance)
        self.hits = 0
        self.misses = 0
        self._key: tuple[object, ...] | None = None
        self._window: np.ndarray | None = None
        self._esdf: Esdf | None = None

    def __call__(self, occupied: np.ndarray, origin: np.ndarray, resolution: float, centre: np.ndarray) -> Esdf:
        """The ESDF over the window around `centre` [m] of the map `occupied` (see local_esdf)."""
        si, sj = window_slices(occupied.shape, origin, resolution, centre, self.half_window)
        window = np.asarray(occupied[si, sj], dtype=bool)
        key = (si.start, si.stop, sj.start, sj.stop, float(resolution), *np.asarray(origin, dtype=float).tolist())
        if self._esdf is not None and key == self._key and np.array_equal(window, self._window):
            self.hits += 1
            return self._esdf
        self.misses += 1
        window_origin = np.asarray(origin, dtype=float) + np.array([si.start, sj.start]) * resolution
        self._key, self._window = key, window.copy()
        self._esdf = esdf_from_occupied(window, window_origin, resolution, self.max_distance)
        return self._esdf
