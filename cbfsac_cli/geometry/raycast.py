"""Exact 2-D ray casting against a WorldGeometry: the simulated LiDAR's ranges.

The obstacles are vertical extrusions (cylinders of `cylinder_radius`, walls as boxes), so a horizontal beam
below `cylinder_height` sees exactly their planar cross-section: circles and rectangles. A wall segment
[[x0, y0], [x1, y1]] is the rectangle spanning the segment lengthwise and +-wall_thickness/2 across it
(the same box sim/scene.py gives PyBullet).

Circles are cast by angular pruning: each circle covers, seen from the origin, only the beams inside
[phi - asin(r / dist), phi + asin(r / dist)], so only those (beam, circle) pairs are solved (a few thousand
instead of beams x circles). Walls are few and are cast against every beam (slab method).

Pure: numpy only. Units: metres and radians; angles are in the world frame.
"""

from __future__ import annotations

import numpy as np

from cbfsac_cli.geometry.world import WorldGeometry

_TINY = 1e-300  # replaces zero direction components in the slab method (avoids 0/0)


def beam_angles(fov_deg: float, beams: int) -> np.ndarray:
    """Beam angles relative to the sensor heading [rad], (beams,), evenly from -fov/2 to +fov/2 inclusive."""
    half = np.deg2rad(fov_deg) / 2.0
    return np.linspace(-half, half, beams)


def _expand_ranges(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """All (position, owner) pairs with lo[owner] <= position < hi[owner]; ragged, without Python loops."""
    counts = np.maximum(hi - lo, 0)
    owner = np.repeat(np.arange(lo.shape[0]), counts)
    starts = np.cumsum(counts) - counts
    pos = np.arange(owner.shape[0]) - np.repeat(starts, counts) + np.repeat(lo, counts)
    return pos, owner


def _beams_in_sectors(angles: np.ndarray, phi: np.ndarray, half: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(beam, sector) index pairs with beam angle within [phi - half, phi + half] modulo 2 pi.

    Beams are sorted once and each sector's beams found by binary search, so the cost grows with the number
    of pairs, not beams x sectors. half <= pi; a sector may repeat a beam (harmless for a minimum).
    """
    wrapped = np.mod(angles + np.pi, 2.0 * np.pi) - np.pi
    order = np.argsort(wrapped, kind="stable")
    sorted_angles = wrapped[order]
    beams, sectors = [], []
    for shift in (-2.0 * np.pi, 0.0, 2.0 * np.pi):
        lo = np.searchsorted(sorted_angles, phi + shift - half, side="left")
        hi = np.searchsorted(sorted_angles, phi + shift + half, side="right")
        pos, owner = _expand_ranges(lo, hi)
        beams.append(order[pos])
        sectors.append(owner)
    return np.concatenate(beams), np.concatenate(sectors)


def cast_circles(origin: np.ndarray, angles: np.ndarray, centres: np.ndarray, radius: float,
                 range_max: float) -> np.ndarray:
    """Distance along each beam to the first circle it enters [m], `inf` where none within range_max.

    origin: (2,) [m]; angles: (n,) world-frame beam angles [rad], any order; centres: (K, 2) [m].
    A beam starting inside a circle reads 0.
    """
    n = angles.shape[0]
    out = np.full(n, np.inf)
    if centres.shape[0] == 0 or n == 0:
        return out
    rel = centres - origin
    dist = np.hypot(rel[:, 0], rel[:, 1])
    near = dist - radius <= range_max
    rel, dist = rel[near], dist[near]
    if rel.shape[0] == 0:
        return out
    # Pairs (beam, circle) whose beam lies within the circle's angular half-width (all beams when inside).
    phi = np.arctan2(rel[:, 1], rel[:, 0])
    half = np.where(dist > radius, np.arcsin(np.minimum(radius / np.maximum(dist, _TINY), 1.0)), np.pi)
    beam_idx, circle_idx = _beams_in_sectors(angles, phi, half + 1e-12)
    if beam_idx.size == 0:
        return out
    d = np.stack([np.cos(angles[beam_idx]), np.sin(angles[beam_idx])], axis=1)
    f = -rel[circle_idx]  # origin - centre
    b = np.einsum("ij,ij->i", f, d)
    c = np.einsum("ij,ij->i", f, f) - radius**2
    disc = b * b - c
    ok = disc >= 0.0
    root = np.sqrt(np.where(ok, disc, 0.0))
    t_enter = -b - root
    t_exit = -b + root
    t = np.where(c <= 0.0, 0.0, t_enter)  # inside the circle: the beam is blocked at once
    t = np.where(ok & (t_exit >= 0.0) & (t <= range_max), t, np.inf)
    np.minimum.at(out, beam_idx, t)
    return out


def cast_boxes(origin: np.ndarray, angles: np.ndarray, walls: np.ndarray, thickness: float,
               range_max: float) -> np.ndarray:
    """Distance along each beam to the first wall box it enters [m], `inf` where none within range_max.

    walls: (M, 2, 2) segments [m]; each is a box of the segment's length and `thickness` across.
    """
    n = angles.shape[0]
    if walls.shape[0] == 0 or n == 0:
        return np.full(n, np.inf)
    p0, p1 = walls[:, 0, :], walls[:, 1, :]
    centre = (p0 + p1) / 2.0
    along = p1 - p0
    length = np.hypot(along[:, 0], along[:, 1])
    ux = along / np.maximum(length, _TINY)[:, None]  # box x axis (along the wall)
    uy = np.stack([-ux[:, 1], ux[:, 0]], axis=1)  # box y axis (across)
    half = np.stack([length / 2.0, np.full_like(length, thickness / 2.0)], axis=1)  # (M, 2)
    rel = origin - centre  # (M, 2)
    o_local = np.stack([np.sum(rel * ux, axis=1), np.sum(rel * uy, axis=1)], axis=1)  # (M, 2)
    d = np.stack([np.cos(angles), np.sin(angles)], axis=1)  # (n, 2)
    d_local = np.stack([d @ ux.T, d @ uy.T], axis=2)  # (n, M, 2)
    d_local = np.where(np.abs(d_local) < _TINY, _TINY, d_local)
    t1 = (-half[None] - o_local[None]) / d_local
    t2 = (half[None] - o_local[None]) / d_local
    t_near = np.minimum(t1, t2).max(axis=2)
    t_far = np.maximum(t1, t2).min(axis=2)
    hit = (t_far >= np.maximum(t_near, 0.0)) & (t_near <= range_max)
    t = np.where(hit, np.maximum(t_near, 0.0), np.inf)
    return t.min(axis=1)


def cast_world(origin: np.ndarray, angles: np.ndarray, geometry: WorldGeometry,
               range_max: float) -> np.ndarray:
    """Exact range to the first obstacle (cylinder or wall) along each world-frame beam [m]; inf = no hit."""
    origin = np.asarray(origin, dtype=float)
    angles = np.asarray(angles, dtype=float)
    circles = cast_circles(origin, angles, np.asarray(geometry.cylinders, dtype=float).reshape(-1, 2),
                           geometry.cylinder_radius, range_max)
    boxes = cast_boxes(origin, angles, np.asarray(geometry.walls, dtype=float).reshape(-1, 2, 2),
                       geometry.wall_thickness, range_max)
    return np.minimum(circles, boxes)
