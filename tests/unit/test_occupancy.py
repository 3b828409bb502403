"""The sensed occupancy grid: only what the beams reached is marked; hits occupied, passes free."""

from __future__ import annotations

import math

import numpy as np
from _geometry_helpers import open_world
from hypothesis import given, settings
from hypothesis import strategies as st

from cbfsac_cli.geometry import occupancy
from cbfsac_cli.geometry.occupancy import OccupancyGrid
from cbfsac_cli.geometry.raycast import beam_angles, cast_world

RES = 0.05


def _scan(world, origin: np.ndarray, heading: float, beams: int = 720) -> tuple[np.ndarray, np.ndarray]:
    angles = beam_angles(270.0, beams) + heading
    range_max = 30.0
    return angles, np.minimum(cast_world(origin, angles, world, range_max), range_max)


def _segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance of points (n, 2) to each segment a (m, 2) - b (m, 2): (n, m)."""
    ab = b - a
    length2 = np.maximum(np.sum(ab * ab, axis=1), 1e-300)  # a beam from inside a cylinder has length 0
    t = np.clip(np.einsum("nmk,mk->nm", points[:, None] - a[None], ab) / length2, 0.0, 1.0)
    closest = a[None] + t[..., None] * ab[None]
    return np.linalg.norm(points[:, None] - closest, axis=2)


def test_single_beam_marks_free_cells_then_one_hit() -> None:
    grid = OccupancyGrid((0.0, 0.0, 2.0, 1.0), RES, 0.0)
    grid.update(np.array([0.0125, 0.5125]), np.array([0.0]), np.array([1.0]), 30.0)
    row = 10  # y = 0.5125 lies in cell row j = 10
    assert grid.occupied[20, row] and grid.occupied.sum() == 1  # end point x = 1.0125 -> cell 20
    assert grid.free[:20, row].all() and grid.free.sum() == 20
    assert grid.unknown.sum() == grid.log_odds.size - 21


def test_max_range_beam_frees_but_marks_no_hit() -> None:
    grid = OccupancyGrid((0.0, 0.0, 2.0, 1.0), RES, 0.0)
    grid.update(np.array([0.0125, 0.5125]), np.array([0.0]), np.array([0.5]), 0.5)
    assert grid.occupied.sum() == 0 and grid.free.sum() == 10


@settings(max_examples=10, deadline=None)
@given(x=st.floats(-1.5, 1.5), y=st.floats(0.0, 3.0), heading=st.floats(-math.pi, math.pi),
       seed=st.integers(0, 1000))
def test_map_never_marks_a_cell_the_beams_did_not_reach(x: float, y: float, heading: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    world = open_world(rng.uniform([-2.5, -1.5], [2.5, 11.0], size=(40, 2)),
                       walls=[[[-2.9, -1.9], [-2.9, 11.9]], [[2.9, -1.9], [2.9, 11.9]]])
    origin = np.array([x, y])
    angles, ranges = _scan(world, origin, heading, beams=60)  # few beams: the brute-force check is O(cells x beams)
    grid = OccupancyGrid(world.bounds, RES, 0.5)
    grid.update(origin, angles, ranges, 30.0)
    i, j = np.nonzero(grid.known)
    centres = grid.cell_centres(i, j)
    ends = origin + ranges[:, None] * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    reach = _segment_distance(centres, np.repeat(origin[None], len(angles), 0), ends).min(axis=1)
    assert np.all(reach <= RES * math.sqrt(2) / 2 + 1e-9)  # every marked cell touches some beam
    # Cells the beams cannot see (behind the robot, outside the 270-degree sector, near it) stay unknown.
    behind = origin - 0.6 * np.array([math.cos(heading), math.sin(heading)])
    bi, bj, inside = grid.cell_index(behind[None])
    if inside[0]:
        assert grid.unknown[bi[0], bj[0]]


def test_hits_land_on_obstacles_and_free_cells_avoid_them() -> None:
    world = open_world([[0.0, 2.0], [1.0, 1.0], [-1.0, 1.5]])
    grid = OccupancyGrid(world.bounds, RES, 0.5)
    for y in (0.0, 0.2, 0.4):  # a few scans while approaching
        origin = np.array([0.0, y])
        grid.update(origin, *_scan(world, origin, math.pi / 2), 30.0)
    occ = grid.cell_centres(*np.nonzero(grid.occupied))
    dist = np.hypot(*(occ[:, None] - world.cylinders[None]).transpose(2, 0, 1)).min(axis=1) - 0.075
    assert occ.shape[0] > 12 and np.all(dist < RES * math.sqrt(2) / 2 + 1e-9)
    free = grid.cell_centres(*np.nonzero(grid.free))
    dist_free = np.hypot(*(free[:, None] - world.cylinders[None]).transpose(2, 0, 1)).min(axis=1)
    assert np.all(dist_free > 0.075 - 1e-9)  # no free cell centre lies inside a cylinder


def test_contrary_evidence_flips_a_cell() -> None:
    grid = OccupancyGrid((0.0, 0.0, 2.0, 1.0), RES, 0.0)
    origin = np.array([0.0125, 0.5125])
    grid.update(origin, np.array([0.0]), np.array([1.0]), 30.0)
    assert grid.occupied[20, 10]
    for _ in range(4):  # the obstacle moved away: beams now pass through the cell
        grid.update(origin, np.array([0.0]), np.array([1.9]), 30.0)
    assert grid.free[20, 10]


def test_thinned_free_space_trace_frees_what_the_dense_scan_frees(monkeypatch) -> None:
    world = open_world([[0.0, 2.0], [1.0, 1.0], [-1.0, 1.5], [0.4, 3.5], [-0.5, 6.0]])
    scans = [(np.array([0.0, y]), _scan(world, np.array([0.0, y]), math.pi / 2)) for y in (0.0, 0.1, 0.2)]
    grids = []
    for thinning in (occupancy.MAX_THINNING, 1):  # 1: every beam traced from the sensor
        monkeypatch.setattr(occupancy, "MAX_THINNING", thinning)
        grid = OccupancyGrid(world.bounds, RES, 0.5)
        for origin, scan in scans:
            grid.update(origin, *scan, 30.0)
        grids.append(grid)
    thinned, dense = grids
    assert np.array_equal(thinned.occupied, dense.occupied)  # hits: every beam, either way
    assert not np.any(thinned.free & ~dense.free)  # never frees a cell the dense trace does not
    # Misses sit along shadow edges and fill in as the robot moves: 1.8 % after one scan, 0.3 % after three.
    assert (dense.free & ~thinned.free).sum() < 0.01 * dense.free.sum()


def _numpy_update(grid: OccupancyGrid, log_odds: np.ndarray, known: np.ndarray, origin: np.ndarray,
                  angles: np.ndarray, ranges: np.ndarray, range_max: float, phase: float) -> None:
    """The whole-grid numpy passes the compiled _fuse_scan replaced, kept as the reference: every sample's cell
    marked, L_FREE where marked, L_HIT at the end points, then the clamps, over the whole grid."""
    trig = (np.cos(angles), np.sin(angles))
    hit = ranges < range_max
    reach = np.minimum(np.where(hit, ranges, range_max), grid._exit_distance(origin, trig))
    hit_cells = grid._hit_cells(origin, trig[0][hit], trig[1][hit], ranges[hit])
    first, last, u0, step_x, step_y = grid._samples(origin, trig, reach, grid._trace_start(angles), phase)
    counts = last - first
    k = np.arange(int(counts.sum()), dtype=np.float32)
    k -= np.repeat((np.cumsum(counts) - counts - first).astype(np.float32), counts)
    if phase:
        k += np.float32(phase)
    nx, ny = grid.shape
    cells = [np.clip(np.floor(k * np.repeat(d, counts) + u0[axis]).astype(np.int64), 0, n - 1)
             for axis, (d, n) in enumerate(((step_x, nx), (step_y, ny)))]
    free = np.zeros(nx * ny, dtype=bool)
    free[cells[0] * ny + cells[1]] = True
    delta = np.where(free, np.float32(occupancy.L_FREE), np.float32(0.0))
    delta[hit_cells] = occupancy.L_HIT
    flat = log_odds.reshape(-1)
    flat += delta
    np.minimum(flat, np.float32(occupancy.L_CLAMP_OCCUPIED), out=flat)
    np.maximum(flat, np.float32(-occupancy.L_CLAMP), out=flat)
    known.reshape(-1)[free] = True
    known.reshape(-1)[hit_cells] = True


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), scans=st.integers(1, 6))
def test_the_compiled_scan_fusion_gives_the_numpy_passes_map_bit_for_bit(seed: int, scans: int) -> None:
    rng = np.random.default_rng(seed)
    world = open_world(rng.uniform([-2.5, 1.0], [2.5, 11.0], size=(int(rng.integers(0, 40)), 2)),
                       walls=[[[-3.0, -2.0], [-3.0, 12.0]]])
    grid = OccupancyGrid(world.bounds, RES, 0.5)
    log_odds, known = grid.log_odds.copy(), grid.known.copy()
    for k in range(scans):
        origin = rng.uniform([-1.5, -1.0], [1.5, 6.0])
        angles, ranges = _scan(world, origin, float(rng.uniform(-math.pi, math.pi)))
        ranges = np.where(rng.random(ranges.shape) < 0.1, 30.0, ranges)  # some beams without a return
        phase = (k * occupancy.SAMPLE_PHASE_STEP) % 1.0
        _numpy_update(grid, log_odds, known, origin, angles, ranges, 30.0, phase)
        grid.update(origin, angles, ranges, 30.0)
        assert np.array_equal(grid.log_odds, log_odds)
        assert np.array_equal(grid.known, known)
