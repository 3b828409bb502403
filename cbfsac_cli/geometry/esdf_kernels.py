"""The ESDF's per-cycle loops, compiled (numba): the exact distance transform, the stamps of new occupied cells,
and the cells a removed one was the nearest source of.

distance_to_occupied(occupied) equals scipy.ndimage.distance_transform_edt(~occupied) bit for bit (both take
the square root of the exact integer squared distance; tests/unit/test_esdf.py compares them on random grids)
at a quarter of its time on the ESDF's boxes: scipy computes the whole feature transform (the nearest cell's
indices) and the distances from it; this computes only the squared distances, by Felzenszwalb and
Huttenlocher's lower envelope of parabolas (Theory of Computing 8, 2012), one pass per axis. distance_at gives
the same values at chosen cells only, which is all IncrementalEsdf._clear needs (bench/sim.py; docs/results.md).

stamp_discs and sourced_from do per cell what IncrementalEsdf did with numpy window operations (~20 us a cell,
a dozen cells a cycle), with the same comparisons, so the same values.

Pure: numpy and numba only. Units: cells, except where a docstring says metres.
"""

from __future__ import annotations

import numba
import numpy as np


def distance_to_occupied(occupied: np.ndarray) -> np.ndarray:
    """Distance [cells] from each cell centre of the boolean grid `occupied` (nx, ny) to the nearest True
    cell's centre. The grid must hold at least one True cell."""
    return _distance_grid(_checked(occupied))


def distance_at(occupied: np.ndarray, cells_i: np.ndarray, cells_j: np.ndarray, *,
                validate: bool = True) -> np.ndarray:
    """distance_to_occupied(occupied) at the cells (cells_i[k], cells_j[k]) only: (k,) [cells]. The column pass
    runs over the whole grid, then each cell searches the columns outward from its own and stops once the
    column offset alone is no nearer than the best found; IncrementalEsdf._clear needs a few hundred to a few
    thousand cells of a box, where the row pass over the targets' rows cost twice as much (docs/performance.md).
    validate=False: the caller guarantees a 2-D grid holding an occupied cell and cells inside it (_clear has
    checked both; the checks cost ~15 us of a ~90 us call)."""
    cells_i = np.ascontiguousarray(cells_i, dtype=np.int64)
    cells_j = np.ascontiguousarray(cells_j, dtype=np.int64)
    if not validate:
        return _distance_cells(np.ascontiguousarray(occupied, dtype=np.bool_), cells_i, cells_j)
    occupied = _checked(occupied)
    nx, ny = occupied.shape
    if cells_i.shape != cells_j.shape or cells_i.ndim != 1:
        raise ValueError("distance_at needs two 1-D index arrays of one length")
    if cells_i.shape[0] and (cells_i.min() < 0 or cells_i.max() >= nx or cells_j.min() < 0 or cells_j.max() >= ny):
        raise ValueError(f"cells outside the {nx} x {ny} grid")
    return _distance_cells(occupied, cells_i, cells_j)


def _checked(occupied: np.ndarray) -> np.ndarray:
    occupied = np.ascontiguousarray(occupied, dtype=np.bool_)
    if occupied.ndim != 2 or not occupied.any():
        raise ValueError("distance_to_occupied needs a 2-D grid with at least one occupied cell")
    return occupied


@numba.njit(cache=True, nogil=True)
def _column_squares(occupied: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled
    """(nx, ny) int: squared distance to the nearest occupied cell of the same column, nx^2 + ny^2 + 1 (more
    than any squared distance on the grid) where the column holds none."""
    nx, ny = occupied.shape
    far = nx * nx + ny * ny + 1
    column = np.empty((nx, ny), np.int64)
    for j in range(ny):
        d = -1
        for i in range(nx):
            d = 0 if occupied[i, j] else (d + 1 if d >= 0 else -1)
            column[i, j] = far if d < 0 else d * d
        d = -1
        for i in range(nx - 1, -1, -1):
            d = 0 if occupied[i, j] else (d + 1 if d >= 0 else -1)
            if d >= 0 and d * d < column[i, j]:
                column[i, j] = d * d
    return column


@numba.njit(cache=True, nogil=True)
def _distance_grid(occupied: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled
    nx, ny = occupied.shape
    column = _column_squares(occupied)
    # Along each row: the lower envelope of the parabolas (j - q)^2 + column[i, q] (integers, exact in floats).
    out = np.empty((nx, ny))
    vertex = np.empty(ny, np.int64)
    bound = np.empty(ny + 1)
    for i in range(nx):
        f = column[i]
        k = 0
        vertex[0] = 0
        bound[0] = -np.inf
        bound[1] = np.inf
        for q in range(1, ny):
            while True:
                v = vertex[k]
                s = ((f[q] + q * q) - (f[v] + v * v)) / (2.0 * (q - v))
                if s > bound[k]:
                    break
                k -= 1
            k += 1
            vertex[k] = q
            bound[k] = s
            bound[k + 1] = np.inf
        k = 0
        for q in range(ny):
            while bound[k + 1] < q:
                k += 1
            v = vertex[k]
            out[i, q] = np.sqrt(float((q - v) * (q - v) + f[v]))
    return out


@numba.njit(cache=True, nogil=True)
def _distance_cells(occupied: np.ndarray, cells_i: np.ndarray,
                    cells_j: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled
    ny = occupied.shape[1]
    column = _column_squares(occupied)
    out = np.empty(cells_i.shape[0])
    for k in range(cells_i.shape[0]):
        row, j = column[cells_i[k]], cells_j[k]
        best = row[j]
        s = 1
        while s * s < best and (j - s >= 0 or j + s < ny):
            if j - s >= 0 and s * s + row[j - s] < best:
                best = s * s + row[j - s]
            if j + s < ny and s * s + row[j + s] < best:
                best = s * s + row[j + s]
            s += 1
        out[k] = np.sqrt(float(best))
    return out


def stamp_reach(stamp: np.ndarray, saturated: float) -> np.ndarray:
    """(2r + 1,) per row of `stamp` (2r + 1, 2r + 1): the largest |column offset| from the centre at which the
    stamp lies below `saturated`, -1 where none does. Beyond it a stamp changes nothing (values never exceed
    the saturation), so the kernels skip the disc's corners (a fifth of the window)."""
    r = stamp.shape[0] // 2
    offsets = np.abs(np.arange(-r, r + 1))
    return np.array([int(offsets[row < saturated].max()) if (row < saturated).any() else -1 for row in stamp],
                    dtype=np.int64)


def stamp_discs(values: np.ndarray, stamp: np.ndarray, reach: np.ndarray, cells: np.ndarray) -> None:
    """values = min(values, stamp centred on each cell) in place: values (nx, ny), stamp (2r + 1, 2r + 1) the
    field of one occupied cell at its centre, reach its stamp_reach, cells (k,) flat indices into values;
    clipped to the grid."""
    _stamp_discs(values, stamp, reach, np.ascontiguousarray(cells, dtype=np.int64))


def sourced_from(values: np.ndarray, stamp: np.ndarray, reach: np.ndarray, cells: np.ndarray,
                 saturated: float) -> np.ndarray:
    """(nx, ny) bool: the grid cells within reach (stamp_reach at `saturated`, the field's max distance) whose
    value equals, within 1e-9, the stamp of one of `cells` (flat indices) at them and lies below `saturated`:
    the cells whose nearest occupied cell may be one of `cells`. (A cell beyond reach with a value within 1e-9
    below saturation took it from another source, so it needs no recomputing.)"""
    out = np.zeros(values.shape, dtype=np.bool_)
    _sourced_from(values, stamp, reach, np.ascontiguousarray(cells, dtype=np.int64), saturated, out)
    return out


@numba.njit(cache=True, nogil=True)
def _stamp_discs(values: np.ndarray, stamp: np.ndarray, reach: np.ndarray,
                 cells: np.ndarray) -> None:  # pragma: no cover - compiled
    nx, ny = values.shape
    r = stamp.shape[0] // 2
    for flat in cells:
        ci, cj = flat // ny, flat % ny
        for i in range(max(ci - r, 0), min(ci + r + 1, nx)):
            half = reach[i - ci + r]
            row, line = stamp[i - ci + r], values[i]
            for j in range(max(cj - half, 0), min(cj + half + 1, ny)):
                line[j] = min(line[j], row[j - cj + r])


@numba.njit(cache=True, nogil=True)
def _sourced_from(values: np.ndarray, stamp: np.ndarray, reach: np.ndarray, cells: np.ndarray, saturated: float,
                  out: np.ndarray) -> None:  # pragma: no cover - compiled
    nx, ny = values.shape
    r = stamp.shape[0] // 2
    for flat in cells:
        ci, cj = flat // ny, flat % ny
        for i in range(max(ci - r, 0), min(ci + r + 1, nx)):
            half = reach[i - ci + r]
            row, line, mark = stamp[i - ci + r], values[i], out[i]
            for j in range(max(cj - half, 0), min(cj + half + 1, ny)):
                v = line[j]
                if abs(v - row[j - cj + r]) <= 1e-9 and v < saturated:
                    mark[j] = True
