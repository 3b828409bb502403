"""The ESDF: grid values vs brute force, interpolant derivatives, incremental updates, and bias on a sensed map."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _geometry_helpers import open_world
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.ndimage import distance_transform_edt

from cbfsac_cli.geometry.esdf import SURFACE_OFFSET_CELLS, Esdf, IncrementalEsdf, esdf_from_occupied
from cbfsac_cli.geometry.esdf_kernels import distance_at, distance_to_occupied
from cbfsac_cli.geometry.occupancy import OccupancyGrid
from cbfsac_cli.geometry.raycast import beam_angles, cast_world

RES = 0.05
ORIGIN = np.array([-1.0, 2.0])


@settings(max_examples=40, deadline=None)
@given(arrays(np.bool_, st.tuples(st.integers(2, 14), st.integers(2, 14)),
              elements=st.sampled_from([False, False, False, False, True])))
def test_grid_values_match_brute_force(occupied: np.ndarray) -> None:
    field = esdf_from_occupied(occupied, ORIGIN, RES, max_distance=0.3)
    i, j = np.indices(occupied.shape)
    centres = ORIGIN + (np.stack([i, j], -1).reshape(-1, 2) + 0.5) * RES
    occ = centres[occupied.reshape(-1)]
    if occ.shape[0]:
        offset = SURFACE_OFFSET_CELLS * RES
        brute = np.linalg.norm(centres[:, None] - occ[None], axis=2).min(axis=1) - offset
        brute = np.where(occupied.reshape(-1), -offset, np.minimum(brute, 0.3))
    else:
        brute = np.full(centres.shape[0], 0.3)
    np.testing.assert_allclose(field.distance(centres), brute, atol=1e-12)  # the interpolant passes nodes


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10_000), nx=st.integers(1, 90), ny=st.integers(1, 90),
       density=st.sampled_from([0.0005, 0.005, 0.05, 0.5, 1.0]))
def test_the_compiled_transform_equals_scipys_bit_for_bit(seed: int, nx: int, ny: int, density: float) -> None:
    rng = np.random.default_rng(seed)
    occupied = rng.random((nx, ny)) < density
    occupied[rng.integers(nx), rng.integers(ny)] = True  # the transform needs one occupied cell
    ref = distance_transform_edt(~occupied)
    assert np.array_equal(distance_to_occupied(occupied), ref)
    cells = rng.integers(0, nx * ny, size=int(rng.integers(0, 40)))
    ci, cj = np.divmod(cells, ny)
    assert np.array_equal(distance_at(occupied, ci, cj), ref[ci, cj])


def test_the_compiled_transform_refuses_a_grid_with_nothing_occupied() -> None:
    with pytest.raises(ValueError, match="at least one occupied cell"):
        distance_to_occupied(np.zeros((4, 5), dtype=bool))
    with pytest.raises(ValueError, match="at least one occupied cell"):
        distance_at(np.zeros((4, 5), dtype=bool), np.array([0]), np.array([0]))


def test_distances_at_cells_outside_the_grid_are_refused() -> None:
    occupied = np.zeros((4, 5), dtype=bool)
    occupied[1, 1] = True
    with pytest.raises(ValueError, match="outside the 4 x 5 grid"):
        distance_at(occupied, np.array([4]), np.array([0]))


def _random_field(seed: int):
    rng = np.random.default_rng(seed)
    return esdf_from_occupied(rng.random((30, 30)) < 0.04, ORIGIN, RES, max_distance=2.0)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 50), u=st.floats(3.0, 26.0), v=st.floats(3.0, 26.0))
def test_gradient_and_hessian_are_the_interpolant_derivatives(seed: int, u: float, v: float) -> None:
    field = _random_field(seed)
    x, y = ORIGIN + np.array([u, v]) * RES
    s = field.sample(x, y)
    eps = 1e-6
    num_grad = np.array([field.distance(np.array([[x + eps, y]]))[0] - field.distance(np.array([[x - eps, y]]))[0],
                         field.distance(np.array([[x, y + eps]]))[0] - field.distance(np.array([[x, y - eps]]))[0]])
    assert math.isclose(s.d, field.distance(np.array([[x, y]]))[0], abs_tol=1e-12)
    np.testing.assert_allclose(s.grad, num_grad / (2 * eps), atol=1e-4)  # C1: 2nd derivative jumps at faces
    gx = (field.sample(x + eps, y).grad - field.sample(x - eps, y).grad) / (2 * eps)
    gy = (field.sample(x, y + eps).grad - field.sample(x, y - eps).grad) / (2 * eps)
    frac = (np.array([u, v]) - 0.5) % 1.0
    if np.all(np.abs(frac - 0.5) < 0.49):  # the Hessian jumps across cell boundaries
        np.testing.assert_allclose(s.hess, np.stack([gx, gy], axis=1), atol=1e-3)
        np.testing.assert_allclose(s.hess, s.hess.T, atol=1e-12)


def test_straight_wall_has_unit_gradient_and_exact_distance() -> None:
    occupied = np.zeros((60, 40), dtype=bool)
    occupied[:5, :] = True  # cells i < 5: x < -0.75, last occupied centre at x = -0.775
    field = esdf_from_occupied(occupied, ORIGIN, RES, max_distance=5.0)
    for x in (-0.6, -0.33, 0.1):
        s = field.sample(x, 3.0)
        assert math.isclose(s.d, x + 0.75 + (0.5 - SURFACE_OFFSET_CELLS) * RES, abs_tol=1e-12)
        np.testing.assert_allclose(s.grad, [1.0, 0.0], atol=1e-12)
        np.testing.assert_allclose(s.hess, np.zeros((2, 2)), atol=1e-9)


def test_empty_map_is_saturated() -> None:
    empty = esdf_from_occupied(np.zeros((10, 10), bool), ORIGIN, RES, max_distance=2.0)
    assert np.all(empty.distance(np.array([[0.0, 0.0], [-0.8, 2.2]])) == 2.0)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), steps=st.integers(1, 8), density=st.sampled_from([0.002, 0.01, 0.05]))
def test_incremental_esdf_equals_the_full_transform_after_any_changes(seed: int, steps: int,
                                                                      density: float) -> None:
    rng = np.random.default_rng(seed)
    shape = (70, 50)
    field = IncrementalEsdf(shape, ORIGIN, RES, max_distance=0.6, rebuild_cells=30)
    occupied = rng.random(shape) < density
    for _ in range(steps):
        esdf = field.update(occupied)
        ref = esdf_from_occupied(occupied, ORIGIN, RES, max_distance=0.6)
        np.testing.assert_allclose(esdf.values, ref.values, rtol=0, atol=1e-12)
        flip = rng.random(shape) < rng.choice([0.0005, 0.003, 0.02])  # few or many cells, both directions
        occupied = occupied ^ flip
    assert field.update(occupied.copy()) is not None


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), steps=st.integers(1, 10), discs=st.integers(1, 6))
def test_incremental_esdf_stays_exact_as_solid_obstacles_move(seed: int, steps: int, discs: int) -> None:
    """Solid discs that move a cell or two each step (movers) and lose edge cells (a scan's noise): the removed
    cells have occupied neighbours, so the search for their dependants is cut to the half-planes they can
    still be nearest in (esdf_kernels.clear_sourced); a cut too far leaves a stale value here."""
    rng = np.random.default_rng(seed)
    shape = (60, 45)
    field = IncrementalEsdf(shape, ORIGIN, RES, max_distance=0.8, rebuild_cells=10_000)
    centres = rng.uniform(0, shape, size=(discs, 2))
    radii = rng.uniform(0.8, 4.0, size=discs)
    ii, jj = np.meshgrid(np.arange(shape[0]), np.arange(shape[1]), indexing="ij")
    for _ in range(steps + 1):
        occupied = np.zeros(shape, bool)
        for (ci, cj), rad in zip(centres, radii, strict=True):
            occupied |= (ii - ci) ** 2 + (jj - cj) ** 2 <= rad**2
        occupied &= rng.random(shape) > 0.1  # holes and ragged edges
        esdf = field.update(occupied)
        np.testing.assert_array_equal(esdf.values, esdf_from_occupied(occupied, ORIGIN, RES, 0.8).values)
        centres += rng.integers(-2, 3, size=centres.shape)
    assert field.rebuilds == 0  # every map went through the increments


def test_incremental_esdf_hands_back_the_same_field_while_the_map_is_unchanged() -> None:
    occupied = np.zeros((40, 40), bool)
    occupied[10, 12] = True
    field = IncrementalEsdf(occupied.shape, ORIGIN, RES, max_distance=1.0)
    first = field.update(occupied)
    assert field.update(occupied.copy()) is first
    occupied[30, 30] = True
    second = field.update(occupied)
    assert second is not first and field.increments == 2 and field.rebuilds == 0
    occupied[10, 12] = False  # the only source near (10, 12) goes: its disc now reads the far cell or saturates
    third = field.update(occupied)
    np.testing.assert_allclose(third.values, esdf_from_occupied(occupied, ORIGIN, RES, 1.0).values, atol=1e-12)


def test_sensed_esdf_is_within_a_cell_of_the_true_clearance() -> None:
    world = open_world([[0.0, 1.5], [0.6, 2.2], [-0.7, 2.6]])
    grid = OccupancyGrid(world.bounds, RES, 0.5)
    for y in np.arange(0.0, 0.8, 0.2):
        origin = np.array([0.0, y])
        angles = beam_angles(270.0, 720) + math.pi / 2
        grid.update(origin, angles, np.minimum(cast_world(origin, angles, world, 30.0), 30.0), 30.0)
    field = esdf_from_occupied(grid.occupied, grid.origin, RES, max_distance=2.0)
    rng = np.random.default_rng(0)
    pts = rng.uniform([-0.9, 0.0], [0.9, 1.2], size=(400, 2))
    true = np.hypot(*(pts[:, None] - world.cylinders[None]).transpose(2, 0, 1)).min(axis=1) - 0.075
    keep = (true > 0.2) & (true < 1.5)
    err = field.distance(pts[keep]) - true[keep]
    assert keep.sum() > 100
    assert np.max(np.abs(err)) < RES  # bias under one cell
    assert -RES < np.mean(err) < 0.0  # slightly conservative on average


def _numpy_stencil(field: Esdf, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The numpy gather the compiled gather_stencil replaced, kept as the reference."""
    nx, ny = field.values.shape
    u = (np.asarray(xy, dtype=float).reshape(-1, 2) - field.origin) / field.resolution - 0.5
    u = np.minimum(np.maximum(u, 0.0), (nx - 1.0, ny - 1.0))
    base = np.maximum(np.minimum(u.astype(np.int64), (nx - 2, ny - 2)), 0)
    frac = u - base
    offsets = np.arange(-1, 3)
    rows = np.minimum(np.maximum(base[:, :1] + offsets, 0), nx - 1)
    cols = np.minimum(np.maximum(base[:, 1:] + offsets, 0), ny - 1)
    return field.values[rows[:, :, None], cols[:, None, :]], frac[:, 0], frac[:, 1]


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), nx=st.integers(1, 30), ny=st.integers(1, 30), n=st.integers(1, 400))
def test_the_compiled_stencil_gathers_what_numpy_indexing_does(seed: int, nx: int, ny: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    field = Esdf(rng.normal(size=(nx, ny)), np.array([-1.0, 2.0]), RES)
    # inside, on the edges and beyond the grid on every side
    xy = field.origin + rng.uniform(-0.2, 1.2, size=(n, 2)) * np.array([nx, ny]) * RES
    xy[: n // 4] = np.round(xy[: n // 4] / RES) * RES  # on cell corners and centres
    for got, expected in zip(field._stencil(xy), _numpy_stencil(field, xy), strict=True):
        assert np.array_equal(got, expected)
