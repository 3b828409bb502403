"""The ESDF's per-cycle loops, compiled (numba): the exact distance transform, the stamps of new occupied cells,
the recomputation of the cells a removed one was the nearest source of, and the interpolation's stencils.

distance_to_occupied(occupied) equals scipy.ndimage.distance_transform_edt(~occupied) bit for bit (both take
the square root of the exact integer squared distance; tests/unit/test_esdf.py compares them on random grids)
at a quarter of its time on the ESDF's boxes: scipy computes the whole feature transform (the nearest cell's
indices) and the distances from it; this computes only the squared distances, by Felzenszwalb and
Huttenlocher's lower envelope of parabolas (Theory of Computing 8, 2012), one pass per axis. distance_at gives
the same values at chosen cells only, by the search clear_sourced runs for the cells it recomputes (its checked
entry point: the tests compare it with scipy).

stamp_discs and clear_sourced do per cell what IncrementalEsdf did with numpy window operations (~20 us a cell,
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


def distance_at(occupied: np.ndarray, cells_i: np.ndarray, cells_j: np.ndarray) -> np.ndarray:
    """distance_to_occupied(occupied) at the cells (cells_i[k], cells_j[k]) only: (k,) [cells]. The column pass
    runs over the whole grid, then each cell searches the columns outward from its own (nearest_square)."""
    occupied = _checked(occupied)
    nx, ny = occupied.shape
    cells_i = np.ascontiguousarray(cells_i, dtype=np.int64)
    cells_j = np.ascontiguousarray(cells_j, dtype=np.int64)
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
    than any squared distance on the grid) where the column holds none. Row by row, all columns at once: the
    grid is row-major, and walking each column down its rows cost 1.5x more (strided loads; docs/performance.md).
    int32: grids up to 32,000 cells a side (far and none^2 stay below 2^31)."""
    nx, ny = occupied.shape
    far = np.int32(nx * nx + ny * ny + 1)
    none = np.int32(nx + ny)  # a run this long is no occupied cell: none^2 > far
    column = np.empty((nx, ny), np.int32)
    run = np.full(ny, none, np.int32)  # distance to the nearest occupied cell met so far in each column
    for i in range(nx):  # from above
        cells, out = occupied[i], column[i]
        for j in range(ny):
            d = np.int32(0) if cells[j] else min(run[j] + np.int32(1), none)
            run[j] = d
            out[j] = min(d * d, far)
    run[:] = none
    for i in range(nx - 1, -1, -1):  # from below
        cells, out = occupied[i], column[i]
        for j in range(ny):
            d = np.int32(0) if cells[j] else min(run[j] + np.int32(1), none)
            run[j] = d
            out[j] = min(out[j], d * d)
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
def _nearest_square(row: np.ndarray, j: int) -> int:  # pragma: no cover - compiled
    """The least squared distance [cells^2] from column j of a row of _column_squares to an occupied cell:
    min over q of (q - j)^2 + row[q], searched outward from j until the column offset alone is no nearer
    (a few hundred to a few thousand cells of a box, where a row pass over the targets' rows cost more:
    docs/performance.md)."""
    ny = row.shape[0]
    best = row[j]
    s = 1
    while s * s < best and (j - s >= 0 or j + s < ny):
        if j - s >= 0 and s * s + row[j - s] < best:
            best = s * s + row[j - s]
        if j + s < ny and s * s + row[j + s] < best:
            best = s * s + row[j + s]
        s += 1
    return best


@numba.njit(cache=True, nogil=True)
def _distance_cells(occupied: np.ndarray, cells_i: np.ndarray,
                    cells_j: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled
    column = _column_squares(occupied)
    out = np.empty(cells_i.shape[0])
    for k in range(cells_i.shape[0]):
        out[k] = np.sqrt(float(_nearest_square(column[cells_i[k]], cells_j[k])))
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


def clear_sourced(values: np.ndarray, stamp: np.ndarray, reach: np.ndarray, cells: np.ndarray,
                  before: np.ndarray, occupied: np.ndarray, saturated: float, offset: float, resolution: float) -> int:
    """Recompute in place the values that came from `cells` (flat indices), occupied in `before` and not in
    `occupied` ((nx, ny) bool, the map before and after); returns how many were recomputed.

    values (nx, ny) [m] is the field of `before`: min over its occupied cells of the stamp (2r + 1, 2r + 1; its
    reach from stamp_reach at `saturated`, the field's max distance [m]), so a value that came from a removed
    cell equals, within 1e-9, that cell's stamp at it and lies below `saturated`. Those cells are found, then
    set to the distance to the nearest cell of `occupied` (at most r away, else saturated) with the distance
    transform's arithmetic, sqrt(integer) * resolution - offset, from the column pass over the found cells' box
    grown by r. One compiled call: the mask, its indices and the box cost ~40 us more in numpy (bench/sim.py).

    Where one of a removed cell's eight neighbours is occupied in `before`, the half-plane of points nearer to
    that neighbour is not searched: a value there is at most the neighbour's distance, below the cell's (square
    roots of distinct integers), so it did not come from the cell, and where it ties one within 1e-9 it came
    from a source that stays or is searched from that neighbour. An obstacle's edge cell has two to five such
    neighbours, and the search shrinks ~3x (bench/sim.py)."""
    return _clear_sourced(values, stamp, reach, np.ascontiguousarray(cells, dtype=np.int64),
                          np.ascontiguousarray(before, dtype=np.bool_), np.ascontiguousarray(occupied, dtype=np.bool_),
                          float(saturated), float(offset), float(resolution))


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
def _clear_sourced(values: np.ndarray, stamp: np.ndarray, reach: np.ndarray, cells: np.ndarray, before: np.ndarray,
                   occupied: np.ndarray, saturated: float, offset: float,
                   resolution: float) -> int:  # pragma: no cover - compiled
    nx, ny = values.shape
    r = stamp.shape[0] // 2
    mark = np.zeros((nx, ny), np.bool_)
    targets = np.empty(nx * ny, np.int64)
    n = 0
    for flat in cells:
        ci, cj = flat // ny, flat % ny
        up, down, right, left = ci + 1 < nx, ci > 0, cj + 1 < ny, cj > 0
        # A neighbour at (di, dj) is nearer than the cell at offsets (a, b) with a di + b dj > (di^2 + dj^2) / 2.
        i_lo = ci if down and before[ci - 1, cj] else max(ci - r, 0)  # (-1, 0): a <= -1
        i_hi = ci if up and before[ci + 1, cj] else min(ci + r, nx - 1)  # (1, 0): a >= 1
        j_lo = cj if left and before[ci, cj - 1] else 0  # (0, -1): b <= -1
        j_hi = cj if right and before[ci, cj + 1] else ny - 1  # (0, 1): b >= 1
        pp = up and right and before[ci + 1, cj + 1]  # (1, 1): a + b >= 2
        mp = down and right and before[ci - 1, cj + 1]  # (-1, 1): b - a >= 2
        pm = up and left and before[ci + 1, cj - 1]  # (1, -1): a - b >= 2
        mm = down and left and before[ci - 1, cj - 1]  # (-1, -1): a + b <= -2
        for i in range(i_lo, i_hi + 1):
            a = i - ci
            half = reach[a + r]
            lo, hi = max(cj - half, j_lo), min(cj + half, j_hi)
            if pp:
                hi = min(hi, cj + 1 - a)
            if mp:
                hi = min(hi, cj + 1 + a)
            if pm:
                lo = max(lo, cj - 1 + a)
            if mm:
                lo = max(lo, cj - 1 - a)
            row, line, seen = stamp[a + r], values[i], mark[i]
            for j in range(lo, hi + 1):
                v = line[j]
                if not seen[j] and abs(v - row[j - cj + r]) <= 1e-9 and v < saturated:
                    seen[j] = True
                    targets[n] = i * ny + j
                    n += 1
    if n == 0:
        return 0
    i0, i1, j0, j1 = nx, -1, ny, -1
    for k in range(n):
        ti, tj = targets[k] // ny, targets[k] % ny
        i0, i1, j0, j1 = min(i0, ti), max(i1, ti), min(j0, tj), max(j1, tj)
    # Only occupied cells within r of a target can be its nearest unsaturated source.
    i0, i1, j0, j1 = max(i0 - r, 0), min(i1 + r + 1, nx), max(j0 - r, 0), min(j1 + r + 1, ny)
    box = occupied[i0:i1, j0:j1]
    if not box.any():
        for k in range(n):
            values[targets[k] // ny, targets[k] % ny] = saturated
        return n
    column = _column_squares(np.ascontiguousarray(box))
    for k in range(n):
        ti, tj = targets[k] // ny, targets[k] % ny
        centre = np.sqrt(float(_nearest_square(column[ti - i0], tj - j0))) * resolution
        values[ti, tj] = min(centre - offset, saturated)
    return n


@numba.njit(cache=True, nogil=True)
def gather_stencil(values: np.ndarray, origin_x: float, origin_y: float, resolution: float,
                   xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """For points xy (n, 2) [m] on the grid `values` (nx, ny) whose cell (0, 0) has its corner at the origin
    [m]: the 4 x 4 values around each point (n, 4, 4), rows and columns base - 1 .. base + 2 clipped to the
    grid (edge values repeat beyond it), and the offsets tx, ty (n,) [cells] from the base cell's centre.
    The base is the cell centre at or below the point, held within 0..n-2, the point within the centres."""
    nx, ny = values.shape
    n = xy.shape[0]
    patch = np.empty((n, 4, 4))
    tx, ty = np.empty(n), np.empty(n)
    for p in range(n):
        u = (xy[p, 0] - origin_x) / resolution - 0.5
        v = (xy[p, 1] - origin_y) / resolution - 0.5
        u = u if u >= 0.0 else 0.0  # numpy's maximum(u, 0.0), then minimum(u, n - 1)
        v = v if v >= 0.0 else 0.0
        u = u if u <= nx - 1.0 else nx - 1.0
        v = v if v <= ny - 1.0 else ny - 1.0
        bi, bj = max(min(int(u), nx - 2), 0), max(min(int(v), ny - 2), 0)  # u, v >= 0: truncation is floor
        tx[p], ty[p] = u - bi, v - bj
        for a in range(4):
            row = min(max(bi - 1 + a, 0), nx - 1)
            for b in range(4):
                patch[p, a, b] = values[row, min(max(bj - 1 + b, 0), ny - 1)]
    return patch, tx, ty
