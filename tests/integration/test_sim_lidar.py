"""The LiDAR and the static scene: numpy cast vs analytic ranges and vs PyBullet's rayTestBatch."""

from __future__ import annotations

import math

import numpy as np
import pybullet as p
import pytest
from _sim_params import LIDAR, barn_world, open_world

from cbfsac_cli.geometry.raycast import cast_world
from cbfsac_cli.sim.lidar import Lidar
from cbfsac_cli.sim.scene import add_ground, add_obstacles


@pytest.fixture()
def client():
    c = p.connect(p.DIRECT)
    yield c
    p.disconnect(physicsClientId=c)


def _pybullet_ranges(client: int, origin: np.ndarray, angles: np.ndarray, z: float, reach: float) -> np.ndarray:
    start = np.column_stack([np.repeat(origin[None], len(angles), 0), np.full(len(angles), z)])
    end = start + reach * np.column_stack([np.cos(angles), np.sin(angles), np.zeros(len(angles))])
    out = np.full(len(angles), np.inf)
    for k in range(0, len(angles), 256):  # rayTestBatch's batch limit is generous; keep batches modest
        hits = p.rayTestBatch(start[k:k + 256].tolist(), end[k:k + 256].tolist(), physicsClientId=client)
        for n, hit in enumerate(hits):
            if hit[0] >= 0:
                out[k + n] = hit[2] * reach
    return out


def _assert_agree(ours: np.ndarray, theirs: np.ndarray) -> None:
    """Within 1 mm on all but grazing beams: a beam skimming a cylinder may touch the 32-gon prism (up to
    0.3 mm off the circle) and not the circle, or the reverse, and then reads the next obstacle behind."""
    finite = np.isfinite(ours) & np.isfinite(theirs)
    close = np.abs(np.where(finite, ours, 0.0) - np.where(finite, theirs, 0.0)) < 1e-3
    same = (np.isinf(ours) & np.isinf(theirs)) | (finite & close)
    assert same.mean() > 0.99, f"{(~same).sum()} of {same.size} beams disagree"


def _random_world(rng: np.random.Generator) -> object:
    xy = rng.uniform([-2.5, 0.5], [2.5, 8.0], size=(150, 2))
    walls = [[[-3.0, -1.0], [-3.0, 9.0]], [[3.0, -1.0], [3.0, 9.0]], [[-3.0, -1.0], [3.0, -1.0]],
             [[0.5, -0.5], [2.0, 0.3]]]  # the last one oblique
    return open_world(xy, walls=walls)


def test_numpy_cast_agrees_with_pybullet_raytest_on_the_static_body(client: int) -> None:
    rng = np.random.default_rng(3)
    world = _random_world(rng)
    add_ground(client)
    bodies = add_obstacles(client, world)
    assert len(bodies) == 1  # one static mesh for 150 cylinders + 4 walls
    angles = np.linspace(-math.pi, math.pi, 1440, endpoint=False)
    for origin in (np.array([0.0, 0.0]), np.array([-1.2, 4.1])):
        ours = cast_world(origin, angles, world, 30.0)
        theirs = _pybullet_ranges(client, origin, angles, LIDAR.mount_z, 30.0)
        assert np.isfinite(ours).sum() > 1000
        _assert_agree(ours, theirs)


def test_a_thousand_cylinders_fit_one_body_and_every_one_is_hit(client: int) -> None:
    xy = np.stack(np.meshgrid(np.arange(40) * 0.3, np.arange(25) * 0.3), axis=-1).reshape(-1, 2)
    bodies = add_obstacles(client, open_world(xy), visual=True)
    assert len(bodies) == 1
    # One ray straight down the gap-free row x = 0.3 k from below the grid to each cylinder's near face.
    starts = [[x, -1.0, 0.3] for x in np.arange(40) * 0.3]
    ends = [[x, 0.0, 0.3] for x in np.arange(40) * 0.3]
    hits = p.rayTestBatch(starts, ends, physicsClientId=client)
    assert all(h[0] == bodies[0] and abs(h[2] - 0.925) < 1e-3 for h in hits)


def test_scan_reads_analytic_ranges_to_a_cylinder_and_a_wall() -> None:
    # Robot at the origin facing +y; LiDAR 0.12 m ahead at (0, 0.12). Cylinder dead ahead, wall to the right.
    world = open_world([[0.0, 3.12]], walls=[[[2.0, -5.0], [2.0, 5.0]]])
    scan = Lidar(world, LIDAR).scan((0.0, 0.0, math.pi / 2))
    ahead = int(np.argmin(np.abs(scan.angles)))  # 720 beams: the nearest is 0.19 deg off the axis
    phi = scan.angles[ahead]
    assert math.isclose(scan.ranges[ahead], 3.0 * math.cos(phi) - math.sqrt(0.075**2 - (3.0 * math.sin(phi))**2),
                        abs_tol=1e-9)
    right = int(np.argmin(np.abs(scan.angles + math.pi / 2)))
    assert math.isclose(scan.ranges[right], (2.0 - 0.075) / math.cos(scan.angles[right] + math.pi / 2),
                        abs_tol=1e-9)
    left = int(np.argmin(np.abs(scan.angles - math.pi / 2)))
    assert scan.ranges[left] == LIDAR.range_max and not scan.hits[left]
    np.testing.assert_allclose(scan.origin, [0.0, 0.12], atol=1e-12)


def test_noise_is_seeded_and_clipped() -> None:
    from dataclasses import replace

    world = open_world([[0.0, 1.0]])
    noisy = Lidar(world, replace(LIDAR, noise_std=0.05))
    a = noisy.scan((0.0, 0.0, math.pi / 2), np.random.default_rng(7)).ranges
    b = noisy.scan((0.0, 0.0, math.pi / 2), np.random.default_rng(7)).ranges
    exact = Lidar(world, LIDAR).scan((0.0, 0.0, math.pi / 2)).ranges
    assert np.array_equal(a, b)
    hit = exact < LIDAR.range_max
    assert 0.02 < np.std(a[hit] - exact[hit]) < 0.08
    assert np.all(a[~hit] == LIDAR.range_max) and np.all(a >= LIDAR.range_min)
    with pytest.raises(ValueError):
        noisy.scan((0.0, 0.0, 0.0))


def test_barn_world_scene_agrees_with_the_numpy_cast(client: int) -> None:
    world = barn_world(1)
    if world is None:
        pytest.skip("BARN grids or geometry/barn.py absent")
    bodies = add_obstacles(client, world)
    origin = np.array(world.start[:2])
    angles = np.linspace(-math.pi, math.pi, 720, endpoint=False)
    ours = cast_world(origin, angles, world, 30.0)
    theirs = _pybullet_ranges(client, origin, angles, LIDAR.mount_z, 30.0)
    assert len(bodies) == 1
    _assert_agree(ours, theirs)
