"""Grid search on the SENSED map: coarsen, inflate by the robot radius, soft proximity cost, 8-connected MCP.

Grid convention (as geometry/occupancy.py): `occupied[i, j]` is the cell covering
x in [x0 + i res, x0 + (i+1) res), y in [y0 + j res, y0 + (j+1) res); unknown cells count as free (optimistic).

Pure: numpy, scipy.ndimage, skimage.graph, geometry/esdf_kernels.py (numba).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from skimage.graph import MCP_Geometric

from cbfsac_cli.geometry.esdf_kernels import distance_to_occupied


@dataclass(frozen=True)
class SearchGrid:
    """A search-ready grid.

    blocked: (nx, ny) bool, cells closer than the inflation radius to an occupied cell.
    cost: (nx, ny) float >= 1 per unit length, inf where blocked (1 + proximity penalty near obstacles).
    clearance: (nx, ny) distance [m] from each cell centre to the nearest occupied cell's boundary.
    origin: (2,) world coordinates of the grid corner [m]; resolution: cell size [m].
    """

    blocked: np.ndarray
    cost: np.ndarray
    clearance: np.ndarray
    origin: np.ndarray
    resolution: float

    def to_cell(self, xy: np.ndarray) -> tuple[int, int]:
        """Cell holding xy (2,) [m], clamped onto the grid (a goal beyond the mapped bounds projects in)."""
        ij = np.floor((np.asarray(xy, dtype=float) - self.origin) / self.resolution).astype(int)
        return int(np.clip(ij[0], 0, self.blocked.shape[0] - 1)), int(np.clip(ij[1], 0, self.blocked.shape[1] - 1))

    def centres(self, cells: np.ndarray) -> np.ndarray:
        """World coordinates (n, 2) [m] of cell centres (n, 2)."""
        return self.origin + (np.asarray(cells, dtype=float) + 0.5) * self.resolution


def coarsen(occupied: np.ndarray, factor: int) -> np.ndarray:
    """Max-pool `occupied` by `factor` (a coarse cell is occupied if any fine cell in it is); pads the edges."""
    occupied = np.asarray(occupied, dtype=bool)
    if factor <= 1:
        return occupied.copy()
    nx, ny = occupied.shape
    cx, cy = -(-nx // factor), -(-ny // factor)
    if (nx, ny) != (cx * factor, cy * factor):  # pad with free cells to whole coarse cells
        padded = np.zeros((cx * factor, cy * factor), dtype=bool)
        padded[:nx, :ny] = occupied
        occupied = padded
    # OR of the factor^2 strided sub-grids: the same as any() over each block, without np.pad / 4-D reductions.
    coarse = occupied[::factor, ::factor].copy()
    for di in range(factor):
        for dj in range(factor):
            if di or dj:
                coarse |= occupied[di::factor, dj::factor]
    return coarse


def build_search_grid(
    occupied: np.ndarray,
    origin: np.ndarray,
    resolution: float,
    search_resolution: float,
    inflation: float,
    proximity_cost: float,
    proximity_band: float,
) -> SearchGrid:
    """Coarsened, inflated search grid with a soft cost that decays linearly over `proximity_band` [m].

    inflation: obstacle inflation [m] (about r_v); proximity_cost: extra cost per unit length [-] at the
    inflation boundary, falling to 0 at inflation + proximity_band, so paths keep off walls when room allows.
    """
    factor = max(1, int(round(search_resolution / resolution)))
    return search_grid_from_coarse(coarsen(occupied, factor), origin, resolution * factor, inflation, proximity_cost,
                                   proximity_band)


def search_grid_from_coarse(coarse: np.ndarray, origin: np.ndarray, res: float, inflation: float,
                            proximity_cost: float, proximity_band: float) -> SearchGrid:
    """The search grid of an already coarsened occupancy `coarse` with cells of `res` [m] (see build_search_grid)."""
    # Distance between centres, less half a cell: the distance to the occupied cell's nearest edge.
    # distance_to_occupied is scipy's distance_transform_edt(~coarse) bit for bit, ~4x faster (esdf_kernels).
    clearance = distance_to_occupied(coarse) * res - 0.5 * res if coarse.any() else np.full(coarse.shape, np.inf)
    blocked = clearance < inflation
    closeness = np.clip(1.0 - (clearance - inflation) / max(proximity_band, 1e-9), 0.0, 1.0)
    cost = np.where(blocked, np.inf, 1.0 + proximity_cost * closeness)
    return SearchGrid(blocked=blocked, cost=cost, clearance=clearance, origin=np.asarray(origin, float), resolution=res)


def nearest_free(grid: SearchGrid, cell: tuple[int, int]) -> tuple[int, int] | None:
    """`cell` if unblocked, else the nearest unblocked cell (Euclidean), None if every cell is blocked."""
    if not grid.blocked[cell]:
        return cell
    if grid.blocked.all():
        return None
    # For each blocked cell the EDT's indices point at its nearest unblocked cell; only the one asked for is used.
    _, indices = ndimage.distance_transform_edt(grid.blocked, return_indices=True)
    return int(indices[0][cell]), int(indices[1][cell])


def search_path(grid: SearchGrid, start: tuple[int, int], goal: tuple[int, int]) -> np.ndarray | None:
    """Minimum-cost 8-connected cell path (n, 2) from start to goal (both unblocked), or None if unreachable."""
    mcp = MCP_Geometric(grid.cost, fully_connected=True)
    cumulative, _ = mcp.find_costs([start], [goal])
    if not np.isfinite(cumulative[goal]):
        return None
    return np.asarray(mcp.traceback(goal), dtype=int)
