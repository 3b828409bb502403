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
