"""True clearance between the robot's footprint rectangle and the obstacles of a WorldGeometry (for metrics).

Signed distance in the plane: positive = gap [m], negative = penetration depth (the smallest translation that
separates the shapes). Cylinders are circles; walls are boxes of the segment's length x `wall_thickness`
(as in geometry/raycast.py and sim/scene.py).

Pure: numpy only.
"""

from __future__ import annotations

import math

import numpy as np

from cbfsac_cli.geometry.raycast import box_frames
from cbfsac_cli.geometry.world import WorldGeometry


def rectangle_to_circles(pose: tuple[float, float, float], length: float, width: float, centres: np.ndarray,
                         radius: float) -> np.ndarray:
    """Signed distance from the rectangle (length x width, centred at pose) to each circle [m], (K,)."""
    if centres.shape[0] == 0:
        return np.zeros(0)
    # Per-axis 1-D arrays: reductions over a (K, 2) array's short axis cost more than the arithmetic.
    c, s = np.cos(pose[2]), np.sin(pose[2])
    rx, ry = centres[:, 0] - pose[0], centres[:, 1] - pose[1]
    ex = np.abs(c * rx + s * ry) - length / 2.0  # > 0 outside the slab along the body x axis
    ey = np.abs(c * ry - s * rx) - width / 2.0
    outside = np.hypot(np.maximum(ex, 0.0), np.maximum(ey, 0.0))
    inside = np.minimum(np.maximum(ex, ey), 0.0)  # <= 0: depth of the centre inside the rectangle
    return outside + inside - radius


def _box_corners(centre: np.ndarray, axis: np.ndarray, half: np.ndarray) -> np.ndarray:
    """Corners (..., 4, 2) of boxes centred at `centre` (..., 2) with unit x-axes `axis` (..., 2) and half-extents
    `half` (..., 2) [m]; one box when the arguments are (2,)."""
    centre, axis, half = (np.asarray(a, dtype=float)[..., None, :] for a in (centre, axis, half))
    normal = np.stack([-axis[..., 1], axis[..., 0]], axis=-1)
    signs = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], dtype=float)
    return centre + signs[:, :1] * half[..., :1] * axis + signs[:, 1:] * half[..., 1:] * normal


def _edge_normals(polys: np.ndarray) -> np.ndarray:
    """Unit edge normals (..., n, 2) of polygons (..., n, 2) (corners in order)."""
    edges = np.roll(polys, -1, axis=-2) - polys
    normals = np.stack([-edges[..., 1], edges[..., 0]], axis=-1)
    return normals / np.hypot(normals[..., 0], normals[..., 1])[..., None]


def _axis_overlaps(p: np.ndarray, q: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Overlap (K, a) of the projections of p (K, n, 2) and q (K, m, 2) onto the axes `normals` (K, a, 2)."""
    proj_p = np.einsum("kni,kai->kna", p, normals)
    proj_q = np.einsum("kmi,kai->kma", q, normals)
    return np.minimum(proj_p.max(1), proj_q.max(1)) - np.maximum(proj_p.min(1), proj_q.min(1))


def _vertex_edge_gaps(points: np.ndarray, polys: np.ndarray) -> np.ndarray:
    """Least distance (K,) from the points (K, n, 2) to the edges of the polygons (K, m, 2) [m]."""
    a = polys[:, :, None, :]  # (K, m, 1, 2): edge starts
    ab = np.roll(polys, -1, axis=1)[:, :, None, :] - a
    rel = points[:, None, :, :] - a  # (K, m, n, 2)
    t = np.clip(np.sum(rel * ab, axis=-1) / np.maximum(np.sum(ab * ab, axis=-1), 1e-300), 0.0, 1.0)
    gap = rel - t[..., None] * ab
    return np.hypot(gap[..., 0], gap[..., 1]).min(axis=(1, 2))


def polygon_distances(p: np.ndarray, qs: np.ndarray) -> np.ndarray:
    """Signed distances (K,) between a convex polygon p (n, 2) and each convex polygon of qs (K, m, 2) [m].

    Separated: the least vertex-to-edge distance. Overlapping: minus the least overlap over the edge normals
    (separating-axis theorem), i.e. the penetration depth. All K pairs at once: no Python loop per wall.
    """
    qs = np.asarray(qs, dtype=float)
    ps = np.broadcast_to(np.asarray(p, dtype=float), (qs.shape[0], *np.shape(p)))
    normals = np.concatenate([_edge_normals(ps), _edge_normals(qs)], axis=1)
    overlap = _axis_overlaps(ps, qs, normals)
    gaps = np.minimum(_vertex_edge_gaps(ps, qs), _vertex_edge_gaps(qs, ps))
    return np.where(np.all(overlap > 0.0, axis=1), -overlap.min(axis=1), gaps)


def polygon_distance(p: np.ndarray, q: np.ndarray) -> float:
    """Signed distance between two convex polygons (corners in order, (n, 2), (m, 2)) [m] (see polygon_distances)."""
    return float(polygon_distances(p, np.asarray(q, dtype=float)[None])[0])


def _points_to_box(points: list[tuple[float, float]], cx: float, cy: float, ax: float, ay: float, hx: float,
                   hy: float) -> tuple[float, float, float]:
    """Points against one box (centre, unit x axis, half-extents) [m]: (least corner-to-box distance, overlap of
    the points' extent with the box along its x axis, the same along its y axis)."""
    gap = math.inf
    u_lo = w_lo = math.inf
    u_hi = w_hi = -math.inf
    for px, py in points:
        rx, ry = px - cx, py - cy
        u, w = rx * ax + ry * ay, ry * ax - rx * ay
        u_lo, u_hi, w_lo, w_hi = min(u_lo, u), max(u_hi, u), min(w_lo, w), max(w_hi, w)
        gap = min(gap, math.hypot(max(abs(u) - hx, 0.0), max(abs(w) - hy, 0.0)))
    return gap, min(u_hi, hx) - max(u_lo, -hx), min(w_hi, hy) - max(w_lo, -hy)


def rectangle_box_distance(pose: tuple[float, float, float], length: float, width: float,
                           box: tuple[float, float, float, float, float, float]) -> float:
    """polygon_distance of the rectangle (length x width at pose) to one box (cx, cy, ax, ay, hx, hy: centre, unit x
    axis, half-extents) [m], specialised to two rectangles on plain floats (the simulator asks every cycle, and
    numpy's per-call cost exceeds this arithmetic): separated (a separating axis among the four edge normals),
    the least corner-to-box distance either way; overlapping, minus the least overlap."""
    x, y, theta = pose
    c, s = math.cos(theta), math.sin(theta)
    hl, hw = length / 2.0, width / 2.0
    cx, cy, ax, ay, hx, hy = box
    signs = ((1, 1), (-1, 1), (-1, -1), (1, -1))
    robot = [(x + i * hl * c - j * hw * s, y + i * hl * s + j * hw * c) for i, j in signs]
    walls = [(cx + i * hx * ax - j * hy * ay, cy + i * hx * ay + j * hy * ax) for i, j in signs]
    gap_r, over_u, over_w = _points_to_box(robot, cx, cy, ax, ay, hx, hy)
    gap_w, over_x, over_y = _points_to_box(walls, x, y, c, s, hl, hw)
    overlaps = (over_u, over_w, over_x, over_y)
    if min(overlaps) > 0.0:
        return -min(overlaps)
    return min(gap_r, gap_w)


def _point_box_distances(xy: np.ndarray, centres: np.ndarray, axes: np.ndarray, half: np.ndarray) -> np.ndarray:
    """Unsigned distance (M,) from the point xy (2,) to each box (centre, unit x-axis, half-extents (M, 2)) [m]."""
    rel = xy - centres
    local = np.stack([np.sum(rel * axes, axis=1), rel[:, 1] * axes[:, 0] - rel[:, 0] * axes[:, 1]], axis=1)
    excess = np.maximum(np.abs(local) - half, 0.0)
    return np.hypot(excess[:, 0], excess[:, 1])


class FootprintClearance:
    """footprint_clearance for one footprint in one world, with the per-world work done once (the simulator asks
    every control cycle). Walls are checked exactly only when they could be the nearest obstacle: a wall whose
    distance from the footprint's centre exceeds the footprint's circumradius by more than the nearest cylinder's
    clearance cannot change the minimum (same result as checking every wall)."""

    def __init__(self, length: float, width: float, geometry: WorldGeometry) -> None:
        self.length, self.width = float(length), float(width)
        self.circumradius = float(np.hypot(length / 2.0, width / 2.0))
        self.centres = np.asarray(geometry.cylinders, float).reshape(-1, 2)
        self.radius = geometry.cylinder_radius
        walls = np.asarray(geometry.walls, float).reshape(-1, 2, 2)
        # The same boxes the LiDAR casts against (centre, unit x axis along the wall, half-extents).
        self.wall_centres, self.wall_axes, _, self.wall_half = box_frames(walls, geometry.wall_thickness)
        self._boxes = [tuple(float(v) for v in row)
                       for row in np.concatenate([self.wall_centres, self.wall_axes, self.wall_half], axis=1)]

    def __call__(self, pose: tuple[float, float, float]) -> float:
        """Least signed distance from the footprint at pose (x [m], y [m], theta [rad]) to any obstacle [m]."""
        circles = rectangle_to_circles(pose, self.length, self.width, self.centres, self.radius)
        best = float(circles.min()) if circles.size else float("inf")
        if self.wall_centres.shape[0] == 0:
            return best
        xy = np.array(pose[:2], dtype=float)
        bound = _point_box_distances(xy, self.wall_centres, self.wall_axes, self.wall_half) - self.circumradius
        # bound > 0: separated, and the wall's distance is >= bound; 1e-9 m covers rounding in the exact value.
        near = ~((bound > 0.0) & (bound > best + 1e-9))
        if not near.any():
            return best
        for k in np.flatnonzero(near).tolist():
            best = min(best, rectangle_box_distance(pose, self.length, self.width, self._boxes[k]))
        return best


def footprint_clearance(pose: tuple[float, float, float], length: float, width: float,
                        geometry: WorldGeometry) -> float:
    """Least signed distance from the footprint (length x width [m] at pose) to any obstacle [m]."""
    return FootprintClearance(length, width, geometry)(pose)
