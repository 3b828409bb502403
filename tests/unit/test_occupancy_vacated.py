"""The sensed map forgets what a moving obstacle left, keeps what stands still, and the ESDF follows it back."""

from __future__ import annotations

import math

import numpy as np
from _geometry_helpers import open_world
from scipy.ndimage import distance_transform_edt

from cbfsac_cli.geometry import occupancy
from cbfsac_cli.geometry.esdf import SURFACE_OFFSET_CELLS, IncrementalEsdf
from cbfsac_cli.geometry.occupancy import OccupancyGrid
from cbfsac_cli.geometry.raycast import beam_angles, cast_world

RES = 0.05  # m
RANGE_MAX = 30.0  # m
NOISE = 0.01  # m, the shipped sensor.noise_std
WALL = [[[-2.9, 4.0], [2.9, 4.0]]]  # behind the cylinders: the beams through their cells end on it
ORIGIN = np.array([0.0, 0.0])
ANGLES = beam_angles(270.0, 720) + math.pi / 2
#: Scans after which every cell of a cylinder that stood 20 scans and left is free again: 5 passes bring a cell
#: from L_CLAMP_OCCUPIED (1.7) to <= 0; cells the beams cross only briefly wait for the free samples' phase to
#: fall in them: 10 scans at most over 200 seeded placements (0.6-3 m ahead), plus 2 of margin.
VACATED_BOUND_SCANS = 12
#: A cell holding a surface point this close to one of its faces [m] shares the returns with its neighbour
#: (one sigma of the range noise), so only farther ones must hold every scan.
FACE_MARGIN = 0.01


def _noisy(exact: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The simulated LiDAR's ranges [m]: Gaussian noise on returns, clipped; RANGE_MAX = no return."""
    noisy = np.where(exact < RANGE_MAX, exact + rng.normal(0.0, NOISE, exact.shape), exact)
    return np.clip(noisy, 0.1, RANGE_MAX)


def _exact(world) -> np.ndarray:
    return np.minimum(cast_world(ORIGIN, ANGLES, world, RANGE_MAX), RANGE_MAX)


def _placements(seed: int, n: int) -> np.ndarray:
    """n cylinder centres (n, 2) [m] 0.5-3 m ahead of ORIGIN, within the field of view."""
    rng = np.random.default_rng(seed)
    return np.stack([rng.uniform(-1.5, 1.5, n), rng.uniform(0.6, 3.0, n)], axis=1)


def _cylinder_cells(grid: OccupancyGrid, centre: np.ndarray) -> np.ndarray:
    """(m, 2) indices of the occupied cells whose centres lie within one cell of the cylinder's disc."""
    ij = np.argwhere(grid.occupied)
    near = np.hypot(*(grid.cell_centres(ij[:, 0], ij[:, 1]) - centre).T) < 0.075 + RES
    return ij[near]


def test_a_vacated_cylinder_is_freed_within_the_bound() -> None:
    rng = np.random.default_rng(7)
    empty = _exact(open_world(np.zeros((0, 2)), walls=WALL))
    # 20 placements: with the samples' phase fixed, ~1 in 5 left a cell its samples skip occupied for good.
    for centre in _placements(1, 20):
        standing = _exact(open_world([centre], walls=WALL))
        grid = OccupancyGrid(open_world([centre]).bounds, RES, 0.5)
        for _ in range(20):  # it stands there: its cells saturate
            grid.update(ORIGIN, ANGLES, _noisy(standing, rng), RANGE_MAX)
        cells = _cylinder_cells(grid, centre)
        saturated = grid.log_odds[cells[:, 0], cells[:, 1]] >= occupancy.L_CLAMP_OCCUPIED - 1e-6
        assert cells.shape[0] >= 2 and saturated.any()
        freed_after = None
        for k in range(1, VACATED_BOUND_SCANS + 1):  # it left: the beams pass through its cells to the wall
            grid.update(ORIGIN, ANGLES, _noisy(empty, rng), RANGE_MAX)
            still = grid.occupied[cells[:, 0], cells[:, 1]]
            if k == 1:
                assert still[saturated].all()  # one pass never clears a confirmed cell (nor a grazing beam)
            if not still.any():
                freed_after = k
                break
        assert freed_after is not None, f"cylinder at {centre}: cells left after {VACATED_BOUND_SCANS} scans"


def test_a_static_cylinder_keeps_its_centre_cells_over_100_noisy_scans() -> None:
    rng = np.random.default_rng(3)
    for centre in _placements(2, 6):
        world = open_world([centre], walls=WALL)
        exact = _exact(world)
        ends = ORIGIN + exact[:, None] * np.stack([np.cos(ANGLES), np.sin(ANGLES)], axis=1)
        on = np.flatnonzero(np.hypot(*(ends - centre).T) < 0.075 + 1e-6)  # beams ending on the cylinder
        grid = OccupancyGrid(world.bounds, RES, 0.5)
        # Centre cells: those holding the middle third of its surface points, away from the cell faces.
        mid = ends[on[on.shape[0] // 3: on.shape[0] - on.shape[0] // 3]]
        u = (mid - grid.origin) / RES
        clear_of_faces = np.min(np.minimum(u % 1.0, 1.0 - u % 1.0), axis=1) * RES >= FACE_MARGIN
        ci, cj, _ = grid.cell_index(mid[clear_of_faces])
        assert ci.shape[0] >= 1
        for k in range(105):
            grid.update(ORIGIN, ANGLES, _noisy(exact, rng), RANGE_MAX)
            if k >= 4:  # after 5 scans: seen every scan since
                assert grid.occupied[ci, cj].all(), f"cylinder at {centre}: a centre cell lost at scan {k}"
                occ = grid.cell_centres(*np.nonzero(grid.occupied))
                gap = np.hypot(*(ends[on][:, None] - occ[None]).transpose(2, 0, 1)).min(axis=1)
                assert gap.max() <= RES  # every surface point it shows stays within a cell of the map


def _scratch_esdf(occupied: np.ndarray, max_distance: float) -> np.ndarray:
    """The from-scratch reference: scipy's exact distance transform of the occupied cells (esdf.py's model)."""
    offset = SURFACE_OFFSET_CELLS * RES
    centre_dist = distance_transform_edt(~occupied) * RES
    return np.minimum(np.where(occupied, -offset, centre_dist - offset), max_distance)


def test_incremental_esdf_grows_back_as_a_vacated_cylinder_clears() -> None:
    rng = np.random.default_rng(11)
    centre = np.array([0.3, 1.2])
    standing = _exact(open_world([centre], walls=WALL))
    empty = _exact(open_world(np.zeros((0, 2)), walls=WALL))
    grid = OccupancyGrid(open_world([centre]).bounds, RES, 0.5)
    field = IncrementalEsdf(grid.shape, grid.origin, grid.resolution, max_distance=2.0)
    probe = np.array([[0.3, 0.9]])  # 0.3 m in front of the cylinder's centre, between it and the sensor
    for _ in range(20):
        grid.update(ORIGIN, ANGLES, _noisy(standing, rng), RANGE_MAX)
        field.update(grid.occupied)
    cells = _cylinder_cells(grid, centre)
    before = float(field.update(grid.occupied).distance(probe)[0])
    rebuilds = field.rebuilds
    for _ in range(VACATED_BOUND_SCANS):
        grid.update(ORIGIN, ANGLES, _noisy(empty, rng), RANGE_MAX)
        esdf = field.update(grid.occupied)
        np.testing.assert_allclose(esdf.values, _scratch_esdf(grid.occupied, 2.0), rtol=0, atol=1e-12)
    assert not grid.occupied[cells[:, 0], cells[:, 1]].any()
    assert field.rebuilds == rebuilds  # the clearing went through the incremental path, not a full rebuild
    after = float(esdf.distance(probe)[0])
    assert before < 0.3 and after > 1.0  # the cylinder's pull is gone: the nearest surface is now the wall


def test_a_cylinder_entering_long_free_space_is_on_the_map_after_one_scan() -> None:
    """A mover crosses cells the sensor has seen free for 10 s: the first scan that hits it marks it (with the
    free side clamped at -3.5, 5 hits were needed and a mover crossing at 1 m/s never appeared)."""
    rng = np.random.default_rng(11)
    empty = _exact(open_world(np.zeros((0, 2)), walls=WALL))
    for centre in _placements(5, 10):
        grid = OccupancyGrid(open_world([centre]).bounds, RES, 0.5)
        for _ in range(100):
            grid.update(ORIGIN, ANGLES, _noisy(empty, rng), RANGE_MAX)
        grid.update(ORIGIN, ANGLES, _noisy(_exact(open_world([centre], walls=WALL)), rng), RANGE_MAX)
        assert _cylinder_cells(grid, centre).shape[0] >= 1, f"cylinder at {centre} not on the map"
