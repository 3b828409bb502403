"""8-connected A* on a C-space grid, with BARN's move rules, for the reference path of a world.

Move rules (as BARN's path search): 8-connected steps between free cells; after the first step the heading may
turn by at most 45 degrees per step; a diagonal step may not squeeze between two blocked orthogonal
neighbours. Cost of a step: its length (1 or sqrt 2 cells) plus CLEARANCE_WEIGHT / d when it enters a cell
within INFLATION_CELLS of an obstacle (d = that cell's distance to the nearest obstacle). BARN's own search adds
a 5 / d term to the priority only; with the weight below our paths have the length of BARN's shipped paths
(same end points, 250 worlds: mean difference -0.35 cells, mean |difference| 0.57 cells, paths of ~40 cells).

Pure: numpy, scipy.ndimage and heapq.
"""

from __future__ import annotations

import heapq
import math

import numpy as np
from scipy.ndimage import distance_transform_edt

#: The 8 headings (drow, dcol) in angular order, so heading i turns by 45 degrees to i - 1 and i + 1.
HEADINGS: tuple[tuple[int, int], ...] = ((0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1), (-1, 0), (-1, 1))
#: Cells at most this far from an obstacle are "close" [cells] (BARN: 0.3 m inflation / 0.15 m cells).
INFLATION_CELLS: float = 2.0
#: Weight of the clearance cost [cells^2]: fitted to BARN's shipped path lengths (see module docstring).
CLEARANCE_WEIGHT: float = 1.0


def _closeness(cspace: np.ndarray) -> np.ndarray:
    """Per cell 1/d for cells within INFLATION_CELLS of an obstacle, else 0 (d = distance to obstacle)."""
    d = distance_transform_edt(cspace == 0)
    return np.where((d > 0) & (d <= INFLATION_CELLS), 1.0 / np.maximum(d, 1e-9), 0.0)


def _allowed_headings(heading: int) -> tuple[int, ...]:
    """Headings reachable from `heading` (-1 = not moving yet: all 8)."""
    if heading < 0:
        return tuple(range(8))
    return ((heading - 1) % 8, heading, (heading + 1) % 8)


def _can_step(cspace: np.ndarray, r: int, c: int, move: tuple[int, int]) -> bool:
    """Whether the step from free cell (r, c) along `move` ends in a free cell without cutting a corner."""
    rows, cols = cspace.shape
    nr, nc = r + move[0], c + move[1]
    if not (0 <= nr < rows and 0 <= nc < cols) or cspace[nr, nc]:
        return False
    diagonal = move[0] != 0 and move[1] != 0
    return not (diagonal and cspace[r + move[0], c] and cspace[r, c + move[1]])


def astar_path(cspace: np.ndarray, start: tuple[int, int], goal: tuple[int, int]) -> np.ndarray | None:
    """Cheapest (n, 2) (row, col) cell path from `start` to `goal` (both included), or None if none exists.

    cspace: (rows, cols), nonzero = blocked. States are (cell, heading) so the turn limit is exact.
    """
    blocked = np.asarray(cspace) != 0
    if blocked[start] or blocked[goal]:
        return None
    closeness = _closeness(blocked)

    def h(cell: tuple[int, int]) -> float:
        return math.hypot(cell[0] - goal[0], cell[1] - goal[1])

    start_state = (start[0], start[1], -1)
    best_g: dict[tuple[int, int, int], float] = {start_state: 0.0}
    parent: dict[tuple[int, int, int], tuple[int, int, int]] = {}
    frontier: list[tuple[float, float, tuple[int, int, int]]] = [(h(start), 0.0, start_state)]
    while frontier:
        _, g, state = heapq.heappop(frontier)
        r, c, heading = state
        if g > best_g[state]:
            continue  # stale entry
        if (r, c) == goal:
            return _trace(parent, state)
        for nh in _allowed_headings(heading):
            move = HEADINGS[nh]
            if not _can_step(blocked, r, c, move):
                continue
            nxt = (r + move[0], c + move[1], nh)
            ng = g + math.hypot(*move) + CLEARANCE_WEIGHT * closeness[nxt[0], nxt[1]]
            if ng < best_g.get(nxt, math.inf):
                best_g[nxt] = ng
                parent[nxt] = state
                heapq.heappush(frontier, (ng + h(nxt[:2]), ng, nxt))
    return None


def _trace(parent: dict[tuple[int, int, int], tuple[int, int, int]], state: tuple[int, int, int]) -> np.ndarray:
    """Cells from the start state to `state` following parent links."""
    cells = [state[:2]]
    while state in parent:
        state = parent[state]
        cells.append(state[:2])
    return np.array(cells[::-1], dtype=np.int64)
