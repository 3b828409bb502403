"""The contract between a distance field (the ESDF of the sensed map) and its users (ZCBF, planner, DWA).

Pure: numpy only.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np


@dataclass(frozen=True)
class FieldSample:
    """d_o and its spatial derivatives at one point.

    d: distance from the point to the nearest sensed obstacle [m].
    grad: (2,) [dd/dx, dd/dy] [-].
    hess: (2, 2) second derivatives [1/m].
    """

    d: float
    grad: np.ndarray
    hess: np.ndarray


class DistanceField(Protocol):
    """A distance field d_o(x, y) that can be queried at any continuous point (metres)."""

    def sample(self, x: float, y: float) -> FieldSample:
        """d_o, grad d_o and its Hessian at (x, y), interpolated."""
        ...

    def distance(self, xy: np.ndarray) -> np.ndarray:
        """d_o at many points: xy (n, 2) [m] -> (n,) [m]."""
        ...


# ----------------------------------------------------------------------------------------------- batched queries
def field_samples(field: DistanceField, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(d (n,) [m], grad (n, 2), Hessian (n, 2, 2) [1/m]) of the field at points xy (n, 2) [m]: one batched query
    where the field offers `samples` (the ESDF does), else point by point."""
    batch = getattr(field, "samples", None)
    if batch is not None:
        return batch(xy)
    points = [field.sample(float(px), float(py)) for px, py in xy]
    return (np.array([pt.d for pt in points], dtype=float), np.array([pt.grad for pt in points], dtype=float),
            np.array([pt.hess for pt in points], dtype=float))


def bounded_curvature(d: np.ndarray, hess: np.ndarray) -> np.ndarray:
    """Hessians (n, 2, 2) of d_o with their eigenvalues clipped to [0, 1/d_o] [1/m] (d (n,) [m]).

    Away from obstacles' medial axis a distance field to convex obstacles has a PSD Hessian of norm <= 1/d_o
    (the curvature of the level set through the point). Where the nearest obstacle switches (the ridges between
    obstacles) the ESDF's bicubic interpolant smooths the kink over a cell and its Hessian reaches -60..+20 1/m:
    the barrier rows, which contain it, then demand metres of motion for a tiny gain (e.g. "be past the ridge":
    accelerate to v_max), and the plan chatters from cycle to cycle. d and grad stay as they are, so h is
    unchanged; only the rows' curvature terms (and h's gradient through grad d_o . e_theta) are tamed.
    """
    a, b, c = hess[:, 0, 0], 0.5 * (hess[:, 0, 1] + hess[:, 1, 0]), hess[:, 1, 1]
    cap = 1.0 / np.maximum(d, 1e-3)
    mean, rad = 0.5 * (a + c), np.hypot(0.5 * (a - c), b)  # eigenvalues mean -/+ rad (closed form, 2x2)
    hi_raw = mean + rad
    keep = (mean - rad >= 0.0) & (hi_raw <= cap)
    if keep.all():
        return hess
    lo, hi = np.minimum(np.maximum(mean - rad, 0.0), cap), np.minimum(np.maximum(hi_raw, 0.0), cap)
    # eigenvector of the larger eigenvalue: (b, hi - a) or (hi - c, b), whichever is better conditioned;
    # a multiple of the identity (rad ~ 0) takes any direction
    first = np.abs(hi_raw - a) >= np.abs(hi_raw - c)
    round_ = rad < 1e-12
    vx = np.where(round_, 1.0, np.where(first, b, hi_raw - c))
    vy = np.where(round_, 0.0, np.where(first, hi_raw - a, b))
    norm = np.hypot(vx, vy)
    vx, vy = vx / norm, vy / norm
    off = (hi - lo) * vx * vy
    clipped = np.stack([hi * vx * vx + lo * (1.0 - vx * vx), off, off, hi * vy * vy + lo * (1.0 - vy * vy)], axis=1)
    return np.where(keep[:, None, None], hess, clipped.reshape(-1, 2, 2))
