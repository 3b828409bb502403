"""The static world in PyBullet: ground plane and ONE static triangle mesh holding every cylinder and wall.

Why a mesh: one body instead of one per obstacle (150 separate bodies measured at ~10x the step
and ray-cast cost), and not a compound of primitives: in PyBullet 3.2.7 rayTest / rayTestBatch miss
children of a compound (createCollisionShapeArray) or multi-link body once it holds a few tens of shapes
(20 cylinders: 24 of 30 beams hit; 100: 20 of 82), so contacts and rays could not be trusted to agree.
A concave static mesh (GEOM_FORCE_CONCAVE_TRIMESH, BVH) is hit exactly.

Cylinders are prisms of CYLINDER_SIDES sides whose vertices sit at r / cos(pi / (2 n)), so the prism's
faces straddle the true circle: the surface is within 0.07 mm of it (n = 64; n = 32 left 1-3 mm errors
on oblique beams), and the numpy cast of geometry/raycast.py agrees with PyBullet to < 1 mm. Walls are boxes
of the segment's length x wall_thickness x cylinder_height (as geometry/raycast.py casts them). Only the
vertical faces are meshed: beams are horizontal and the robot stays below the 1 m tops.

I/O edge: every PyBullet call passes physicsClientId; the body ids stay in sim/.
"""

from __future__ import annotations

import numpy as np

from cbfsac_cli.geometry.world import WorldGeometry
from cbfsac_cli.sim._pybullet import p
from cbfsac_cli.sim.robot import CHASSIS_GROUP, GROUND_GROUP, OBSTACLE_GROUP, PLANE_LATERAL_FRICTION, WHEEL_GROUP

#: Sides of the prism standing in for each cylinder [-].
CYLINDER_SIDES: int = 64

_OBSTACLE_RGBA = [0.55, 0.55, 0.6, 1.0]
_MOVER_RGBA = [0.85, 0.35, 0.2, 1.0]


def add_ground(client: int) -> int:
    """A static ground plane z = 0 with the friction the skid-steer model was tuned with."""
    shape = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=client)
    plane = p.createMultiBody(0.0, shape, physicsClientId=client)
    p.changeDynamics(plane, -1, lateralFriction=PLANE_LATERAL_FRICTION, physicsClientId=client)
    p.setCollisionFilterGroupMask(plane, -1, GROUND_GROUP, CHASSIS_GROUP | WHEEL_GROUP, physicsClientId=client)
    return plane


def _walls_of_rings(rings: np.ndarray, height: float) -> tuple[np.ndarray, np.ndarray]:
    """Vertical side faces of closed polygons `rings` (K, n, 2) [m] from z = 0 to `height`.

    Returns vertices (K * 2n, 3) and triangle indices (K * 2n, 3).
    """
    k, n, _ = rings.shape
    bottom = np.concatenate([rings, np.zeros((k, n, 1))], axis=2)
    top = np.concatenate([rings, np.full((k, n, 1), height)], axis=2)
    vertices = np.concatenate([bottom, top], axis=1).reshape(-1, 3)
    base = (np.arange(k) * 2 * n)[:, None]
    i = np.arange(n)[None, :] + base
    j = (np.arange(n)[None, :] + 1) % n + base
    tris = np.concatenate([np.stack([i, j, j + n], axis=2), np.stack([i, j + n, i + n], axis=2)], axis=1)
    return vertices, tris.reshape(-1, 3)


def _cylinder_rings(geometry: WorldGeometry) -> np.ndarray:
    """(K, CYLINDER_SIDES, 2) prism outlines of the cylinders [m]."""
    n = CYLINDER_SIDES
    radius = geometry.cylinder_radius / np.cos(np.pi / (2 * n))
    ang = np.arange(n) * 2.0 * np.pi / n
    ring = radius * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    return np.asarray(geometry.cylinders, dtype=float).reshape(-1, 1, 2) + ring[None]


def _wall_rings(geometry: WorldGeometry) -> np.ndarray:
    """(M, 4, 2) rectangle outlines of the wall boxes [m]."""
    walls = np.asarray(geometry.walls, dtype=float).reshape(-1, 2, 2)
    along = walls[:, 1] - walls[:, 0]
    unit = along / np.maximum(np.hypot(along[:, 0], along[:, 1]), 1e-300)[:, None]
    across = 0.5 * geometry.wall_thickness * np.stack([-unit[:, 1], unit[:, 0]], axis=1)
    p0, p1 = walls[:, 0], walls[:, 1]
    return np.stack([p0 - across, p1 - across, p1 + across, p0 + across], axis=1)


def obstacle_mesh(geometry: WorldGeometry) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (V, 3) [m] and triangles (T, 3) of every obstacle's vertical faces."""
    parts = [_walls_of_rings(r, geometry.cylinder_height)
             for r in (_cylinder_rings(geometry), _wall_rings(geometry)) if r.shape[0]]
    vertices, tris, offset = [], [], 0
    for v, t in parts:
        vertices.append(v)
        tris.append(t + offset)
        offset += v.shape[0]
    if not vertices:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    return np.concatenate(vertices), np.concatenate(tris)


def add_obstacles(client: int, geometry: WorldGeometry, visual: bool = False) -> list[int]:
    """The static obstacle body (a list: empty for a world without obstacles)."""
    vertices, tris = obstacle_mesh(geometry)
    if tris.shape[0] == 0:
        return []
    mesh = {"vertices": vertices.tolist(), "indices": tris.reshape(-1).astype(int).tolist()}
    collision = p.createCollisionShape(p.GEOM_MESH, flags=p.GEOM_FORCE_CONCAVE_TRIMESH, **mesh,
                                       physicsClientId=client)
    shape_visual = -1
    if visual:
        shape_visual = p.createVisualShape(p.GEOM_MESH, rgbaColor=_OBSTACLE_RGBA, **mesh, physicsClientId=client)
    body = p.createMultiBody(0.0, collision, shape_visual, physicsClientId=client)
    # GROUND_GROUP in the mask too: rayTest's rays carry Bullet's default group (1); static-static pairs
    # (ground, obstacles) are never tested anyway.
    p.setCollisionFilterGroupMask(body, -1, OBSTACLE_GROUP, CHASSIS_GROUP | GROUND_GROUP, physicsClientId=client)
    return [body]


def add_movers(client: int, centres: np.ndarray, radius: float, height: float, visual: bool = False) -> list[int]:
    """One kinematic cylinder body per mover (mass 0: moved by the simulator, pushed by nothing), at `centres`
    (K, 2) [m]. Separate bodies, not a compound: rays and contacts miss a compound's children (module doc)."""
    shape = p.createCollisionShape(p.GEOM_CYLINDER, radius=radius, height=height, physicsClientId=client)
    shape_visual = -1
    if visual:
        shape_visual = p.createVisualShape(p.GEOM_CYLINDER, radius=radius, length=height, rgbaColor=_MOVER_RGBA,
                                           physicsClientId=client)
    bodies = []
    for x, y in np.asarray(centres, dtype=float).reshape(-1, 2).tolist():
        body = p.createMultiBody(0.0, shape, shape_visual, basePosition=[x, y, 0.5 * height],
                                 physicsClientId=client)
        p.setCollisionFilterGroupMask(body, -1, OBSTACLE_GROUP, CHASSIS_GROUP | GROUND_GROUP,
                                      physicsClientId=client)
        bodies.append(body)
    return bodies


def remove_bodies(client: int, bodies: list[int]) -> None:
    """Remove bodies (the last episode's movers) from the client."""
    for body in bodies:
        p.removeBody(body, physicsClientId=client)
