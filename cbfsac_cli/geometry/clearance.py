"""True clearance between the robot's footprint rectangle and the obstacles of a WorldGeometry (for metrics).

Signed distance in the plane: positive = gap [m], negative = penetration depth (the smallest translation that
separates the shapes). Cylinders are circles; walls are boxes of the segment's length x `wall_thickness`
(as in geometry/raycast.py and sim/scene.py).

Pure: numpy only.
"""

from __future__ import annotations

import numpy as np

from cbfsac_cli.geometry.world import WorldGeometry


def _to_body(points: np.ndarray, pose: tuple[float, float, float]) -> np.ndarray:
    """World points (n, 2) [m] in the body frame of pose (x, y, theta) [m, m, rad]."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    rel = points - np.array([pose[0], pose[1]])
    return np.stack([c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1]], axis=1)


def rectangle_to_circles(pose: tuple[float, float, float], length: float, width: float, centres: np.ndarray,
                         radius: float) -> np.ndarray:
    """Signed distance from the rectangle (length x width, centred at pose) to each circle [m], (K,)."""
    if centres.shape[0] == 0:
        return np.zeros(0)
    local = np.abs(_to_body(centres, pose))
    half = np.array([length / 2.0, width / 2.0])
    excess = local - half  # > 0 outside the slab along that axis
    outside = np.hypot(*np.maximum(excess, 0.0).T)
    inside = np.minimum(excess.max(axis=1), 0.0)  # <= 0: depth of the centre inside the rectangle
    return outside + inside - radius


def _box_corners(centre: np.ndarray, axis: np.ndarray, half: np.ndarray) -> np.ndarray:
    """Corners (4, 2) of the box centred at `centre` with unit x-axis `axis` and half-extents `half` [m]."""
    normal = np.array([-axis[1], axis[0]])
    signs = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], dtype=float)
    return centre + signs[:, :1] * half[0] * axis + signs[:, 1:] * half[1] * normal


def _point_segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from each point (n, 2) to the segment a-b [m]."""
    ab = b - a
    t = np.clip(((points - a) @ ab) / max(float(ab @ ab), 1e-300), 0.0, 1.0)
    return np.hypot(*(points - (a + t[:, None] * ab)).T)


def polygon_distance(p: np.ndarray, q: np.ndarray) -> float:
    """Signed distance between two convex polygons (corners in order, (n, 2), (m, 2)) [m].

    Separated: the least vertex-to-edge distance. Overlapping: minus the least overlap over the edge normals
    (separating-axis theorem), i.e. the penetration depth.
    """
    overlaps = []
    for poly in (p, q):
        edges = np.roll(poly, -1, axis=0) - poly
        normals = np.stack([-edges[:, 1], edges[:, 0]], axis=1)
        normals /= np.hypot(*normals.T)[:, None]
        proj_p, proj_q = p @ normals.T, q @ normals.T
        overlaps.append(np.minimum(proj_p.max(0), proj_q.max(0)) - np.maximum(proj_p.min(0), proj_q.min(0)))
    overlap = np.concatenate(overlaps)
    if np.all(overlap > 0.0):
        return -float(overlap.min())
    gaps = [
        _point_segment_distance(a_poly, b_poly[i], b_poly[(i + 1) % len(b_poly)]).min()
        for a_poly, b_poly in ((p, q), (q, p))
        for i in range(len(b_poly))
    ]
    return float(min(gaps))


def rectangle_to_walls(pose: tuple[float, float, float], length: float, width: float, walls: np.ndarray,
                       thickness: float) -> np.ndarray:
    """Signed distance from the rectangle (length x width at pose) to each wall box [m], (M,)."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    robot = _box_corners(np.array(pose[:2]), np.array([c, s]), np.array([length / 2.0, width / 2.0]))
    out = np.empty(walls.shape[0])
    for k, (p0, p1) in enumerate(walls):
        along = p1 - p0
        wall_len = float(np.hypot(*along))
        box = _box_corners((p0 + p1) / 2.0, along / wall_len, np.array([wall_len / 2.0, thickness / 2.0]))
        out[k] = polygon_distance(robot, box)
    return out


def footprint_clearance(pose: tuple[float, float, float], length: float, width: float,
                        geometry: WorldGeometry) -> float:
    """Least signed distance from the footprint (length x width [m] at pose) to any obstacle [m]."""
    circles = rectangle_to_circles(pose, length, width, np.asarray(geometry.cylinders, float).reshape(-1, 2),
                                   geometry.cylinder_radius)
    walls = rectangle_to_walls(pose, length, width, np.asarray(geometry.walls, float).reshape(-1, 2, 2),
                               geometry.wall_thickness)
    both = np.concatenate([circles, walls])
    return float(both.min()) if both.size else float("inf")
