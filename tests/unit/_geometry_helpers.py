"""A hand-built WorldGeometry for the pure geometry tests (BARN-sized cylinders and walls)."""

from __future__ import annotations

import math

import numpy as np

from cbfsac_cli.geometry.world import WorldGeometry


def open_world(cylinders: np.ndarray | list, walls: np.ndarray | list | None = None,
               start: tuple[float, float, float] = (0.0, 0.0, math.pi / 2),
               goal: tuple[float, float] = (0.0, 10.0)) -> WorldGeometry:
    """Cylinders r 0.075 m, h 1 m at `cylinders` (K, 2) [m]; 0.15 m thick walls (M, 2, 2) [m]."""
    cyl = np.asarray(cylinders, dtype=float).reshape(-1, 2)
    wall = np.asarray(walls if walls is not None else [], dtype=float).reshape(-1, 2, 2)
    return WorldGeometry(cylinders=cyl, cylinder_radius=0.075, cylinder_height=1.0, walls=wall,
                         wall_thickness=0.15, start=start, goal=goal, bounds=(-3.0, -2.0, 3.0, 12.0))
