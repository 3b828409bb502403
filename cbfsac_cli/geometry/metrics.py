"""The five BARN difficulty metrics of a world (Perille et al., SSRR 2020, "Benchmarking Metric Ground Navigation").

All metrics are measured on the C-space grid (1 = blocked), in cell units, and averaged over the path cells
(the repeated first path point included, as BARN does). Definitions, per free cell:

- distance to closest obstacle: Euclidean distance to the nearest blocked cell;
- average visibility: along the 8 grid directions, count the free cells from the cell itself up to the first
  blocked cell; rays that leave the map first are ignored; the mean over the remaining rays is rounded down
  (BARN's metrics were computed with integer division);
- dispersion: 16 rays (8 grid directions + the 8 knight directions) of reach `DISPERSION_RADIUS` steps
  (some knight steps count 2, see `_dispersion_step_cost`) are marked "hits an obstacle" or not; the metric
  counts the changes between consecutive rays around the circle;
- characteristic dimension: along each of the 4 axes (horizontal, vertical, 2 diagonals), the free length in
  both directions, not counting the cell itself (a diagonal step is sqrt 2 long); the minimum over the axes;
- tortuosity (a path property, not averaged): arc length of the path / chord between its end points.

Pure: numpy and scipy.ndimage only.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import distance_transform_edt

#: Reach of the dispersion rays [steps]; BARN uses 3.
DISPERSION_RADIUS: int = 3

#: The 8 grid directions (drow, dcol).
_DIRECTIONS_8: tuple[tuple[int, int], ...] = tuple(
    (dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if (dr, dc) != (0, 0)
)

#: The 4 axes of the characteristic dimension (each taken in both directions).
_AXES_4: tuple[tuple[int, int], ...] = ((0, 1), (1, 1), (1, 0), (1, -1))

#: The 16 dispersion rays in the order BARN visits them. The third quadrant is listed out of angular order
#: ((-2,-1), (-1,-1), (-1,-2)); changes are counted between neighbours in THIS order, so it is kept to reproduce
#: BARN's shipped metrics.
_DISPERSION_RAYS: tuple[tuple[int, int], ...] = (
    (0, 1), (1, 2), (1, 1), (2, 1), (1, 0), (2, -1), (1, -1), (1, -2),
    (0, -1), (-2, -1), (-1, -1), (-1, -2), (-1, 0), (-2, 1), (-1, 1), (-1, 2),
)  # fmt: skip

_FREE, _BLOCKED, _OUTSIDE = 0, 1, 2


def _ray_states(cspace: np.ndarray, step: tuple[int, int], n_steps: int) -> np.ndarray:
    """States of the cells k * step away from every cell, k = 0..n_steps-1: (n_steps, rows, cols).

    State 0 = free, 1 = blocked, 2 = outside the map.
    """
    rows, cols = cspace.shape
    r = np.arange(rows)[None, :, None] + step[0] * np.arange(n_steps)[:, None, None]
    c = np.arange(cols)[None, None, :] + step[1] * np.arange(n_steps)[:, None, None]
    inside = (r >= 0) & (r < rows) & (c >= 0) & (c < cols)
    blocked = cspace[np.clip(r, 0, rows - 1), np.clip(c, 0, cols - 1)] != 0
    return np.where(inside, blocked.astype(np.int8), np.int8(_OUTSIDE))


def _free_run(cspace: np.ndarray, step: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Per cell: number of consecutive free cells from the cell itself along `step`, and whether the run ends
    at a blocked cell (True) or at the map edge (False)."""
    n_steps = max(cspace.shape) + 1  # long enough that every ray ends blocked or outside
    states = _ray_states(cspace, step, n_steps)
    run = np.cumprod(states == _FREE, axis=0).sum(axis=0)
    end_state = np.take_along_axis(states, run[None], axis=0)[0]
    return run, end_state == _BLOCKED


def _dispersion_step_cost(step: tuple[int, int]) -> int:
    """Steps of reach one move along a dispersion ray uses up.

    BARN charges 2 only when a component equals +2, so the knight rays (1, -2), (-2, -1), (-1, -2), (-2, 1)
    reach as far as the grid rays; kept to reproduce BARN's shipped metrics.
    """
    return 2 if 2 in step else 1


def distance_to_closest_obstacle(cspace: np.ndarray) -> np.ndarray:
    """Euclidean distance of every cell to the nearest blocked cell [cells] (0 on blocked cells)."""
    return distance_transform_edt(cspace == 0)


def average_visibility(cspace: np.ndarray) -> np.ndarray:
    """Per cell: floor of the mean free run (self included) over the 8 directions whose ray hits an obstacle
    [cells]; 0 on blocked cells."""
    total = np.zeros(cspace.shape, dtype=np.int64)
    count = np.zeros(cspace.shape, dtype=np.int64)
    for step in _DIRECTIONS_8:
        run, hits = _free_run(cspace, step)
        total += np.where(hits, run, 0)
        count += hits
    return total // np.maximum(count, 1)


def dispersion(cspace: np.ndarray, radius: int = DISPERSION_RADIUS) -> np.ndarray:
    """Per cell: changes between consecutive of the 16 rays (hit an obstacle within `radius` steps or not)."""
    hits = []
    for step in _DISPERSION_RAYS:
        n_reach = -(-radius // _dispersion_step_cost(step))
        states = _ray_states(cspace, step, n_reach + 1)[1:]
        hits.append((states == _BLOCKED).any(axis=0))
    ring = np.stack(hits)
    changes = (ring != np.roll(ring, -1, axis=0)).sum(axis=0)
    return np.where(cspace == 0, changes, 0)


def characteristic_dimension(cspace: np.ndarray) -> np.ndarray:
    """Per cell: the smallest, over the 4 axes, free length through the cell (self excluded) [cells]."""
    widths = []
    for step in _AXES_4:
        forward, _ = _free_run(cspace, step)
        backward, _ = _free_run(cspace, (-step[0], -step[1]))
        widths.append((forward - 1 + backward - 1) * np.hypot(*step))
    return np.where(cspace == 0, np.min(widths, axis=0), 0.0)


def tortuosity(path: np.ndarray) -> float:
    """Arc length of the (n, 2) cell path divided by the distance between its end points [-]."""
    pts = np.asarray(path, dtype=float)
    arc = float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())
    chord = float(np.linalg.norm(pts[-1] - pts[0]))
    return arc / chord if chord > 0 else 1.0


def barn_metrics(cspace: np.ndarray, path: np.ndarray) -> np.ndarray:
    """The five metrics in METRIC_NAMES order: four per-cell fields averaged over the path, then tortuosity."""
    rows, cols = np.asarray(path)[:, 0], np.asarray(path)[:, 1]
    fields = (
        distance_to_closest_obstacle(cspace),
        average_visibility(cspace),
        dispersion(cspace),
        characteristic_dimension(cspace),
    )
    return np.array([*(float(f[rows, cols].mean()) for f in fields), tortuosity(path)])
