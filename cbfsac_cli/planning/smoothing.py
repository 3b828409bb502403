"""C2 smoothing of a grid path: resample by arc length, fit a cubic smoothing spline, sample it densely.

Pure: numpy, scipy.interpolate.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import splev, splprep


@dataclass(frozen=True)
class GeometricPath:
    """A smooth planar path sampled densely.

    points: (n, 2) [m]; s: (n,) arc length from the first point [m]; heading: (n,) tangent angle [rad];
    kappa: (n,) signed curvature [1/m].
    """

    points: np.ndarray
    s: np.ndarray
    heading: np.ndarray
    kappa: np.ndarray

    @property
    def length(self) -> float:
        return float(self.s[-1])


def truncate_polyline(points: np.ndarray, length: float) -> tuple[np.ndarray, bool]:
    """The first `length` [m] of the polyline (n, 2), and whether anything was cut."""
    points = np.asarray(points, dtype=float)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    if s[-1] <= length:
        return points, False
    k = int(np.searchsorted(s, length))  # s[k-1] < length <= s[k]
    frac = (length - s[k - 1]) / (s[k] - s[k - 1])
    end = points[k - 1] + frac * (points[k] - points[k - 1])
    return np.vstack([points[:k], end]), True


def resample_polyline(points: np.ndarray, spacing: float) -> np.ndarray:
    """Points every `spacing` [m] along the polyline (ends kept), at least 5 so a cubic fit is defined."""
    points = np.asarray(points, dtype=float)
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    keep = np.concatenate([[True], seg > 1e-9])  # repeated points break the parametrisation
    points, s = points[keep], np.concatenate([[0.0], np.cumsum(seg[seg > 1e-9])])
    count = max(5, int(np.ceil(s[-1] / spacing)) + 1)
    target = np.linspace(0.0, s[-1], count)
    if s[-1] <= 0.0:
        return np.repeat(points[:1], count, axis=0)
    return np.column_stack([np.interp(target, s, points[:, 0]), np.interp(target, s, points[:, 1])])


def smooth_path(points: np.ndarray, spacing: float, tolerance: float, sample_ds: float) -> GeometricPath:
    """Cubic smoothing spline through the resampled polyline, sampled every ~sample_ds [m].

    spacing: resampling step before the fit [m]; tolerance: RMS deviation the spline may take from the
    resampled points [m] (about half a search cell smooths away the grid staircase); ends are kept (to ~0.1 mm)
    by weighting them heavily, so the path still starts at the robot.
    """
    pts = resample_polyline(points, spacing)
    n = pts.shape[0]
    chord = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    if chord[-1] <= 1e-9:
        zeros = np.zeros(n)
        return GeometricPath(points=pts, s=zeros, heading=zeros, kappa=zeros)
    weights = np.ones(n)
    weights[[0, -1]] = 100.0
    tck, _ = splprep(pts.T, u=chord, w=weights, k=3, s=n * tolerance**2)
    u = np.linspace(0.0, chord[-1], max(5, int(np.ceil(chord[-1] / sample_ds)) + 1))
    x, y = splev(u, tck)
    dx, dy = splev(u, tck, der=1)
    ddx, ddy = splev(u, tck, der=2)
    dense = np.column_stack([x, y])
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(dense, axis=0), axis=1))])
    speed2 = np.maximum(dx * dx + dy * dy, 1e-12)
    kappa = (dx * ddy - dy * ddx) / speed2**1.5
    return GeometricPath(points=dense, s=s, heading=np.arctan2(dy, dx), kappa=kappa)
