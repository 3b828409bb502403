"""Plain data describing a world: the BARN grid and its metric geometry.

Pure: numpy only. Units: grid cells for `grid`, `cspace`, `path`; metres for `WorldGeometry`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: The five BARN difficulty metrics, in the order of BARN's `metrics_files` (cell units, averaged over path cells).
METRIC_NAMES: tuple[str, ...] = (
    "distance_to_closest_obstacle",
    "average_visibility",
    "dispersion",
    "characteristic_dimension",
    "tortuosity",
)
#: World families: "static" (the grid is all there is) and "dynamic" (the same grids, with moving obstacles added
#: by whoever runs the episode).
WORLD_FAMILIES: tuple[str, ...] = ("static", "dynamic")


@dataclass(frozen=True)
class World:
    """One navigation world of a named set.

    grid: (30, 30) uint8, 1 = obstacle cell (rows across the corridor, columns along travel).
    cspace: grid dilated by a 5x5 square (robot = 2 cells each side of its centre).
    path: (n, 2) int (row, col) C-space cells of an 8-connected A* path from column 0 to column 29.
    metrics: the five BARN difficulty metrics (see METRIC_NAMES), NaN where unknown.
    family: one of WORLD_FAMILIES; "dynamic" worlds get moving obstacles besides the grid's.
    """

    set_name: str
    world_id: int
    grid: np.ndarray
    cspace: np.ndarray
    path: np.ndarray
    metrics: np.ndarray = field(default_factory=lambda: np.full(5, np.nan))
    fill: float | None = None  # fill probability p of the generator, when known
    smoothing: int | None = None  # smoothing iterations s of the generator, when known
    family: str = "static"

    def __post_init__(self) -> None:
        if self.family not in WORLD_FAMILIES:
            raise ValueError(f"world {self.key}: family {self.family!r} is not one of {WORLD_FAMILIES}")

    @property
    def key(self) -> str:
        """`SET:ID`, the world's name everywhere in the tool."""
        return f"{self.set_name}:{self.world_id}"


@dataclass(frozen=True)
class WorldGeometry:
    """A world in metres, as the BARN Gazebo worlds place it.

    cylinders: (K, 2) centres (x, y) of the obstacle cylinders [m]; all of radius `cylinder_radius`.
    walls: (M, 2, 2) wall segments [[x0, y0], [x1, y1]] [m], modelled as boxes of `wall_thickness`.
    start: (x, y, yaw) start pose [m, m, rad]; goal: (x, y) [m].
    bounds: (xmin, ymin, xmax, ymax) of the arena the sensed map must cover [m].
    """

    cylinders: np.ndarray
    cylinder_radius: float
    cylinder_height: float
    walls: np.ndarray
    wall_thickness: float
    start: tuple[float, float, float]
    goal: tuple[float, float]
    bounds: tuple[float, float, float, float]
