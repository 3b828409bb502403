"""The sensed occupancy map: a log-odds grid in world coordinates, updated ONLY from LiDAR scans.

Cell (i, j) covers x in [x0 + i res, x0 + (i+1) res), y in [y0 + j res, y0 + (j+1) res): the first index
runs along x, the second along y. A cell is UNKNOWN until a beam reaches it; then it is OCCUPIED when its
log-odds is > 0 and FREE otherwise. Ground truth never enters here.

Inverse sensor model, per scan: every cell a beam passes through before its end point gains L_FREE (once per
scan, however many beams cross it); the cell holding a beam's end point gains L_HIT, and is not freed by
the same scan. A beam with no return (range >= range_max) frees cells up to range_max and hits nothing.
Log-odds stay within [-L_CLAMP, L_CLAMP_OCCUPIED] so the map can change its mind: the free side is bounded
above -L_HIT, so one hit marks a cell however long it was seen free (a mover at 1 m/s crosses a 5 cm cell in
half a scan period; at -3.5 it took 5 hits and a crossing mover never entered the map), and the occupied side
at two hits' worth, so 5 passes (0.5 s at 10 Hz) free the cells a mover left (scripts/vacated_cells.py).

Beam traversal is sampled: points every SAMPLE_STEP_CELLS cells along each beam, so a cell a beam only
clips may be skipped in a scan, but a cell is never marked that no beam reaches. The samples' phase along
the beams moves by SAMPLE_PHASE_STEP of a step every scan, so a sensor at rest does not skip the same cells
for ever (with a fixed phase 2-4 % of the crossed cells were never freed: a mover's hit there stayed).

Near the sensor evenly spaced beams are far denser than the grid (720 beams over 270 degrees lie 0.7 cm
apart at 1 m), so free space is traced with beams thinned by distance: at range r only every m-th beam,
m the largest power of two (<= MAX_THINNING) that keeps neighbouring traced beams within one cell
(m * spacing * r <= resolution). Beam b is traced from the range where its level (the largest power of two
dividing b) is first needed. The traced lines stay at most a cell apart everywhere, as the dense scan's
are within 7.6 m, for ~half the samples in clutter; hits are registered for every beam.

Pure: numpy and numba only. Units: metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

#: Log-odds added to a beam's end-point cell (p = 0.70 per hit) [-].
L_HIT: float = 0.85
#: Log-odds added to a cell a beam passes through (p = 0.40 per pass) [-]; weaker than a hit because beams
#: grazing a thin cylinder cross the cells of its rim.
L_FREE: float = -0.4
#: Bound on the free side [-]: the log-odds stay >= -L_CLAMP > -L_HIT, so one hit marks a long-free cell.
L_CLAMP: float = 0.8
#: Bound on the occupied side [-]: 5 passes (0.5 s) free a cell a mover left, however long it stood there (3.5: 9).
L_CLAMP_OCCUPIED: float = 1.7
#: Per-scan shift of the free samples' phase along the beams [samples] (golden ratio): at a fixed phase a resting
#: sensor never frees the 2-4 % of crossed cells its samples skip, so a mover's hit there stays for good.
SAMPLE_PHASE_STEP: float = 0.6180339887
#: Spacing of the free-space samples along a beam [cells]. One cell, not half: within 7.6 m the 720 beams
#: are closer together than a cell, so neighbours fill what one beam skips, at half the cost (6 -> 3 ms).
SAMPLE_STEP_CELLS: float = 1.0
#: Largest thinning of the beams traced for free space near the sensor [beams] (see module doc).
MAX_THINNING: int = 16


@dataclass(frozen=True)
class MapParams:
    """Sensed-map settings.

    resolution: cell size [m]. margin: extent of the map beyond the world bounds on every side [m].
    esdf_max_distance: distance at which d_o saturates [m].
    """

    resolution: float
    margin: float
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
        self._trace_key: tuple[int, float] | None = None
        self._trace = np.zeros(0)
        self._scans = 0  # scans fused so far: sets the free samples' phase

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
        angles = np.asarray(angles, dtype=float)
        ranges = np.asarray(ranges, dtype=float)
        trig = (np.cos(angles), np.sin(angles))  # once: the three passes below all need them
        hit = ranges < range_max
        reach = np.minimum(np.where(hit, ranges, range_max), self._exit_distance(origin, trig))
        hit_cells = self._hit_cells(origin, trig[0][hit], trig[1][hit], ranges[hit])  # repeats: same value
        phase = (self._scans * SAMPLE_PHASE_STEP) % 1.0
        self._scans += 1
        first, last, u0, step_x, step_y = self._samples(origin, trig, reach, self._trace_start(angles), phase)
        _fuse_scan(self.log_odds.reshape(-1), self.known.reshape(-1), self.shape[0], self.shape[1], first, last,
                   np.float32(phase), u0[0], u0[1], step_x, step_y, hit_cells)

    def _trace_start(self, angles: np.ndarray) -> np.ndarray:
        """Range [m] from which each beam is traced for free space (module doc); zeros unless evenly spaced."""
        n = angles.shape[0]
        if n < 2 or np.ptp(np.diff(angles)) > 1e-9:
            return np.zeros(n)
        spacing = abs(float(angles[1] - angles[0]))
        key = (n, round(spacing, 12))
        if key != self._trace_key:  # the same scan pattern every cycle: computed once
            self._trace_key, self._trace = key, self._thinned_start(n, spacing)
        return self._trace

    def _thinned_start(self, n: int, spacing: float) -> np.ndarray:
        """Trace start [m] of n beams `spacing` [rad] apart: resolution / (2 level spacing), 0 at the top level."""
        level = np.full(n, MAX_THINNING)
        b = np.arange(1, n)
        level[1:] = np.minimum(b & -b, MAX_THINNING)  # largest power of two dividing b
        return np.where(level >= MAX_THINNING, 0.0, self.resolution / (2.0 * level * max(spacing, 1e-12)))

    def _exit_distance(self, origin: np.ndarray, trig: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
        """Distance along each beam (cos, sin of its angle) at which it leaves the map rectangle [m] (0 if it
        never is inside)."""
        upper = self.origin + np.array(self.shape) * self.resolution
        t_far = None
        for axis, d in enumerate(trig):  # per axis: no (n, 2) temporaries
            d = np.where(np.abs(d) < 1e-12, 1e-12, d)
            far = np.maximum((self.origin[axis] - origin[axis]) / d, (upper[axis] - origin[axis]) / d)
            t_far = far if t_far is None else np.minimum(t_far, far)
        return np.maximum(t_far, 0.0)

    def _samples(self, origin: np.ndarray, trig: tuple[np.ndarray, np.ndarray], reach: np.ndarray,
                 trace_start: np.ndarray,
                 phase: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Each beam's free-space samples (beams as cos, sin): sample k lies at floor(u0 + (k + phase) du) [cells]
        (float32, phase in [0, 1) [samples]) for first <= k < last, where last = ceil(reach / step - phase) and
        first is the first sample at or beyond the beam's trace_start [m]; returns (first, last) (n,) int64,
        u0 (2,) float32 [cells] and du per axis (n,) float32 [cells]."""
        size = SAMPLE_STEP_CELLS * self.resolution  # [m]
        last = np.maximum(np.ceil(reach / size - phase), 0).astype(np.int64)
        first = np.minimum(np.maximum(np.ceil(trace_start / size - phase), 0).astype(np.int64), last)
        u0 = ((origin - self.origin) / self.resolution).astype(np.float32)
        return (first, last, u0, (SAMPLE_STEP_CELLS * trig[0]).astype(np.float32),
                (SAMPLE_STEP_CELLS * trig[1]).astype(np.float32))

    def _hit_cells(self, origin: np.ndarray, cos: np.ndarray, sin: np.ndarray, ranges: np.ndarray) -> np.ndarray:
        """Flat indices of the cells holding the end points of the beams (cos, sin of their angles) on the map."""
        xy = origin + ranges[:, None] * np.stack([cos, sin], axis=1)
        i, j, inside = self.cell_index(xy)
        return i[inside] * self.shape[1] + j[inside]


@numba.njit(cache=True, nogil=True)
def _fuse_scan(log_odds: np.ndarray, known: np.ndarray, nx: int, ny: int, first: np.ndarray, last: np.ndarray,
               phase: np.float32, u0x: np.float32, u0y: np.float32, step_x: np.ndarray, step_y: np.ndarray,
               hits: np.ndarray) -> None:  # pragma: no cover - compiled
    """One scan into the flat log-odds and known arrays: L_FREE once to every cell holding a free sample
    (OccupancyGrid._samples), L_HIT once to each cell of `hits` (flat indices) instead, then the clamps. One
    pass over the samples and the cells they touch, in float32 with numpy's rounding (sample positions
    k + phase, times du, plus u0; k is exact in float32, a beam's samples staying far below 2^24; the add, then
    min and max): the same map as the whole-grid numpy passes it replaced (tests/unit/test_occupancy.py), a
    little faster (0.48 -> 0.45 ms a scan, bench/sim.py): the samples themselves are the work."""
    touched = np.empty(nx * ny, np.int64)
    mark = np.zeros(nx * ny, np.uint8)  # 1 free, 2 hit
    n = 0
    for b in range(first.shape[0]):
        sx, sy = step_x[b], step_y[b]
        for k in range(first[b], last[b]):
            kk = np.float32(k) + phase if phase else np.float32(k)
            i = min(max(int(math.floor(kk * sx + u0x)), 0), nx - 1)  # the far edge's rounding may step out
            j = min(max(int(math.floor(kk * sy + u0y)), 0), ny - 1)
            c = i * ny + j
            if mark[c] == 0:
                mark[c] = 1
                touched[n] = c
                n += 1
    for c in hits:
        if mark[c] == 0:
            touched[n] = c
            n += 1
        mark[c] = 2
    free, hit = np.float32(L_FREE), np.float32(L_HIT)
    high, low = np.float32(L_CLAMP_OCCUPIED), np.float32(-L_CLAMP)
    for t in range(n):
        c = touched[t]
        value = log_odds[c] + (hit if mark[c] == 2 else free)
        log_odds[c] = max(min(value, high), low)
        known[c] = True
