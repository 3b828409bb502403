"""The sensed occupancy map: a log-odds grid in world coordinates, updated ONLY from LiDAR scans.

Cell (i, j) covers x in [x0 + i res, x0 + (i+1) res), y in [y0 + j res, y0 + (j+1) res): the first index
runs along x, the second along y. A cell is UNKNOWN until a beam reaches it; then it is OCCUPIED when its
log-odds is > 0 and FREE otherwise. Ground truth never enters here.

Inverse sensor model, per scan: every cell a beam passes through before its end point gains L_FREE (once per
scan, however many beams cross it); the cell holding a beam's end point gains L_HIT, and is not freed by
the same scan. A beam with no return (range >= range_max) frees cells up to range_max and hits nothing.
Log-odds stay within [-L_CLAMP, L_CLAMP] so the map can change its mind.

Beam traversal is sampled: points every SAMPLE_STEP_CELLS cells along each beam, so a cell a beam only
clips may be skipped (never marked), but a cell is never marked that no beam reaches.

Pure: numpy only. Units: metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Log-odds added to a beam's end-point cell (p = 0.70 per hit) [-].
L_HIT: float = 0.85
#: Log-odds added to a cell a beam passes through (p = 0.40 per pass) [-]; weaker than a hit because beams
#: grazing a thin cylinder cross the cells of its rim.
L_FREE: float = -0.4
#: Bound on |log-odds| [-]: about 6 scans of contrary evidence flip a cell.
L_CLAMP: float = 3.5
#: Spacing of the free-space samples along a beam [cells]. One cell, not half: within 7.6 m the 720 beams
#: are closer together than a cell, so neighbours fill what one beam skips, at half the cost (6 -> 3 ms).
SAMPLE_STEP_CELLS: float = 1.0


@dataclass(frozen=True)
class MapParams:
    """Sensed-map settings.

    resolution: cell size [m]. margin: extent of the map beyond the world bounds on every side [m].
    esdf_half_window: half-side of the square ESDF window around the robot [m].
    esdf_max_distance: distance at which d_o saturates [m].
    """

    resolution: float
    margin: float
    esdf_half_window: float
    esdf_max_distance: float


class OccupancyGrid:
    """Log-odds occupancy grid over `bounds` (xmin, ymin, xmax, ymax) [m] plus `margin` on every side."""

    def __init__(self, bounds: tuple[float, float, float, float], resolution: float, margin: float) -> None:
        xmin, ymin, xmax, ymax = bounds
        self.resolution = float(resolution)
        self.origin = np.array([xmin - margin, ymin - margin], dtype=float)
        nx = int(np.ceil((xmax - xmin + 2.0 * margin) / resolution))
        ny = int(np.ceil((ymax - ymin + 2.0 * margin) / resolution))
        self.log_odds = np.zeros((nx, ny), dtype=np.float32)
        self.known = np.zeros((nx, ny), dtype=bool)
        self.version = 0  # bumped whenever the occupied set changes (lets users cache derived fields)

    @property
    def shape(self) -> tuple[int, int]:
        return self.log_odds.shape  # type: ignore[return-value]

    @property
    def occupied(self) -> np.ndarray:
        """(nx, ny) bool: seen and more likely occupied than free."""
        return self.known & (self.log_odds > 0.0)

    @property
    def free(self) -> np.ndarray:
        """(nx, ny) bool: seen and not occupied."""
        return self.known & (self.log_odds <= 0.0)

    @property
    def unknown(self) -> np.ndarray:
        """(nx, ny) bool: never reached by a beam."""
        return ~self.known

    def cell_centres(self, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        """World coordinates (n, 2) [m] of the centres of cells (i, j)."""
        return self.origin + (np.stack([i, j], axis=-1) + 0.5) * self.resolution

    def cell_index(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(i, j, inside) of the cells holding world points xy (n, 2) [m]; `inside` False off the map."""
        ij = np.floor((np.asarray(xy, dtype=float) - self.origin) / self.resolution).astype(np.int64)
        nx, ny = self.shape
        inside = (ij[:, 0] >= 0) & (ij[:, 0] < nx) & (ij[:, 1] >= 0) & (ij[:, 1] < ny)
        return ij[:, 0], ij[:, 1], inside

    def update(self, origin: np.ndarray, angles: np.ndarray, ranges: np.ndarray, range_max: float) -> None:
        """Fuse one scan: beams from `origin` (2,) [m] at world-frame `angles` (n,) [rad] with `ranges` (n,) [m].

        ranges >= range_max (or inf) are no-return beams.
        """
        origin = np.asarray(origin, dtype=float)
        ranges = np.asarray(ranges, dtype=float)
        hit = ranges < range_max
        reach = np.minimum(np.where(hit, ranges, range_max), self._exit_distance(origin, angles))
        flat_size = self.log_odds.size
        hit_mask = np.zeros(flat_size, dtype=bool)
        hit_mask[self._hit_cells(origin, angles[hit], ranges[hit])] = True
        free_mask = self._free_mask(origin, angles, reach).reshape(-1) & ~hit_mask
        before = self.occupied
        flat = self.log_odds.reshape(-1)
        flat[free_mask] += L_FREE
        flat[hit_mask] += L_HIT
        np.clip(flat, -L_CLAMP, L_CLAMP, out=flat)
        self.known.reshape(-1)[free_mask | hit_mask] = True
        if not np.array_equal(before, self.occupied):
            self.version += 1

    def _exit_distance(self, origin: np.ndarray, angles: np.ndarray) -> np.ndarray:
        """Distance along each beam at which it leaves the map rectangle [m] (0 if it never is inside)."""
        upper = self.origin + np.array(self.shape) * self.resolution
        t_far = None
        for axis, d in enumerate((np.cos(angles), np.sin(angles))):  # per axis: no (n, 2) temporaries
            d = np.where(np.abs(d) < 1e-12, 1e-12, d)
            far = np.maximum((self.origin[axis] - origin[axis]) / d, (upper[axis] - origin[axis]) / d)
            t_far = far if t_far is None else np.minimum(t_far, far)
        return np.maximum(t_far, 0.0)

    def _free_mask(self, origin: np.ndarray, angles: np.ndarray, reach: np.ndarray) -> np.ndarray:
        """(nx, ny) bool: cells holding a sample strictly before some beam's reach.

        Sample k of a beam lies at floor(u0 + k du) (float32, k < ceil(reach / step)); the arithmetic is kept
        exactly as it was when this returned flat indices for a bincount, with fewer passes over the samples.
        """
        step = SAMPLE_STEP_CELLS
        counts = np.ceil(reach / (step * self.resolution)).astype(np.int64)  # samples k step, k < count
        starts = (np.cumsum(counts) - counts).astype(np.float32)  # exact: sample counts stay far below 2**24
        k = np.arange(int(counts.sum()), dtype=np.float32)
        k -= np.repeat(starts, counts)  # index of each sample along its own beam
        u0 = (origin - self.origin) / self.resolution  # [cells]
        nx, ny = self.shape
        index = []
        for axis, (d, n) in enumerate(((np.cos(angles), nx), (np.sin(angles), ny))):
            u = k * np.repeat((step * d).astype(np.float32), counts)
            u += np.float32(u0[axis])
            # Reach is clipped to the map's exit, so only rounding at the far edge can step outside: clip.
            cell = np.floor(u, out=u).astype(np.int64)  # int64: numpy scatters with intp indices ~2x faster
            index.append(np.clip(cell, 0, n - 1, out=cell))
        flat = index[0] * ny
        flat += index[1]
        mask = np.zeros(nx * ny, dtype=bool)
        mask[flat] = True
        return mask.reshape(nx, ny)

    def _hit_cells(self, origin: np.ndarray, angles: np.ndarray, ranges: np.ndarray) -> np.ndarray:
        """Flat indices of the cells holding the beams' end points (those on the map)."""
        xy = origin + ranges[:, None] * np.stack([np.cos(angles), np.sin(angles)], axis=1)
        i, j, inside = self.cell_index(xy)
        return i[inside] * self.shape[1] + j[inside]
