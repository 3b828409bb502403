"""BARN worlds in metres: obstacle cylinders, containment walls, start/goal, the reference path and its score.

Conventions (BARN Gazebo worlds and the BARN Challenge, Perille et al. SSRR 2020):
- grid cell (row, col) -> cylinder centre x = -4.425 + 0.15 * row, y = 5.175 + 0.15 * col [m]
  (rows run across the corridor, columns along travel, +y);
- a filled cell whose 8 neighbours are all filled (inside the grid) carries no cylinder: it is hidden;
- the BARN Challenge maps its reference path cells with a different offset, x = -4.575 + 0.15 * row,
  y = 5.075 + 0.15 * col; only that mapping reproduces the Challenge's optimal times (barn_summary.csv to
  5e-5 m), so `challenge_path_m` uses it while `cells_to_m` uses the Gazebo one.

Pure: numpy only.
"""

from __future__ import annotations

import numpy as np

from cbfsac_cli.geometry.world import WorldGeometry

#: Grid cell size = cylinder diameter [m].
CELL_SIZE: float = 0.15
#: Obstacle cylinder radius and height [m].
CYLINDER_RADIUS: float = 0.075
CYLINDER_HEIGHT: float = 1.0
#: Centre of cell (0, 0) in the Gazebo world [m].
GRID_ORIGIN: tuple[float, float] = (-4.425, 5.175)
#: Origin the BARN Challenge uses to turn path cells into metres [m] (see module docstring).
CHALLENGE_PATH_ORIGIN: tuple[float, float] = (-4.575, 5.075)
#: Start pose (x [m], y [m], yaw [rad]) and goal (x, y) [m] of the BARN Challenge.
START_POSE: tuple[float, float, float] = (-2.25, 3.0, float(np.pi / 2))
GOAL_XY: tuple[float, float] = (-2.25, 13.0)
#: Arena the sensed map must cover (xmin, ymin, xmax, ymax) [m]: the walls plus margin, up past the goal.
ARENA_BOUNDS: tuple[float, float, float, float] = (-4.6, -0.1, 0.1, 14.5)
#: Reference speed of the Challenge's optimal time [m/s].
OPTIMAL_SPEED: float = 2.0
#: Containment walls as segments [m], each modelled as a box of width 2 * CYLINDER_RADIUS along its segment
#: (no end caps). BARN builds them from cylinders: the back wall at y = 0.075 for x = -4.425 .. -0.075, the side
#: walls at x = -4.425 and -0.075 for y = 0.225 .. 5.025, continued by grid rows 0 and 29. The segments are
#: stretched so the boxes cover those cylinders without gaps: the back wall to the cylinders' outer edges, the
#: side walls from the back wall's centre line to the centre of the first grid-row cylinder (y = 5.175).
CONTAINMENT_WALLS: np.ndarray = np.array(
    [
        [[-4.5, 0.075], [0.0, 0.075]],
        [[-4.425, 0.075], [-4.425, 5.175]],
        [[-0.075, 0.075], [-0.075, 5.175]],
    ]
)


def cells_to_m(cells: np.ndarray, origin: tuple[float, float] = GRID_ORIGIN) -> np.ndarray:
    """(n, 2) (row, col) cells -> (n, 2) (x, y) centres [m]."""
    rc = np.asarray(cells, dtype=float).reshape(-1, 2)
    return np.column_stack((origin[0] + CELL_SIZE * rc[:, 0], origin[1] + CELL_SIZE * rc[:, 1]))


def hidden_cells(grid: np.ndarray) -> np.ndarray:
    """Boolean mask of filled cells whose 8 neighbours are all filled; cells on the grid border never are."""
    filled = np.asarray(grid) != 0
    hidden = np.zeros_like(filled)
    inner = np.ones_like(filled[1:-1, 1:-1])
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            inner &= filled[1 + dr : filled.shape[0] - 1 + dr, 1 + dc : filled.shape[1] - 1 + dc]
    hidden[1:-1, 1:-1] = inner
    return hidden


def cylinder_centres(grid: np.ndarray) -> np.ndarray:
    """(K, 2) (x, y) centres [m] of the visible obstacle cylinders, in row-major cell order."""
    visible = (np.asarray(grid) != 0) & ~hidden_cells(grid)
    return cells_to_m(np.argwhere(visible))


def world_geometry(grid: np.ndarray) -> WorldGeometry:
    """A BARN grid as its Gazebo world: cylinders, containment walls, start, goal and arena bounds."""
    return WorldGeometry(
        cylinders=cylinder_centres(grid),
        cylinder_radius=CYLINDER_RADIUS,
        cylinder_height=CYLINDER_HEIGHT,
        walls=CONTAINMENT_WALLS.copy(),
        wall_thickness=2 * CYLINDER_RADIUS,
        start=START_POSE,
        goal=GOAL_XY,
        bounds=ARENA_BOUNDS,
    )


def challenge_path_m(path: np.ndarray) -> np.ndarray:
    """The BARN Challenge reference path [m]: start, the A* path cells (Challenge mapping), goal."""
    return np.vstack((START_POSE[:2], cells_to_m(path, CHALLENGE_PATH_ORIGIN), GOAL_XY))


def path_length(points_m: np.ndarray) -> float:
    """Length of a polyline [m]."""
    return float(np.linalg.norm(np.diff(np.asarray(points_m, dtype=float), axis=0), axis=1).sum())


def optimal_time(path_m: np.ndarray, v: float = OPTIMAL_SPEED) -> float:
    """OT of the BARN score: length of `path_m` [m] / v [m/s] -> [s]."""
    return path_length(path_m) / v


#: Lower clip of T in the BARN score [OT]: today's Challenge (2 OT, score at most 0.5) and the 2022-2023 one
#: (4 OT, at most 0.25, the metric the organisers' published baselines use).
FASTEST_OT: float = 2.0
FASTEST_OT_2022: float = 4.0


def barn_score(success: bool, t: float, ot: float, fastest: float = FASTEST_OT) -> float:
    """BARN Challenge score of one run: success * OT / clip(T, fastest OT, 8 OT) [-], in 0.125 .. 1 / fastest
    on success."""
    if not success:
        return 0.0
    return float(ot / np.clip(t, fastest * ot, 8.0 * ot))


def rescore(score: np.ndarray | float, fastest: float = FASTEST_OT_2022) -> np.ndarray | float:
    """The score a run with today's BARN score `score` gets with the lower clip at `fastest` >= 2 OT: the same
    below 1 / fastest, 1 / fastest above (T < fastest OT), so it needs neither T nor OT."""
    return np.minimum(score, 1.0 / fastest)
