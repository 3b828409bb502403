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

    Angles are measured from the first beam, in [0, 2 pi): a sector then wraps past 2 pi at most once, and for
    a scan with a blind sector the wrap point lies in it, so the second search rarely runs. Beams are sorted
    once and each sector's beams found by binary search: the cost grows with the number of pairs, not
    beams x sectors. half <= pi; a sector may repeat a beam (harmless for a minimum).
    """
    turn = 2.0 * np.pi
    ref = float(angles[0])
    rel = np.mod(angles - ref, turn)
    order = np.argsort(rel, kind="stable")
    sorted_rel = rel[order]
    start = np.mod(phi - half - ref, turn)
    end = start + 2.0 * half
    lo = np.searchsorted(sorted_rel, start, side="left")
    hi = np.searchsorted(sorted_rel, end, side="right")
    pos, owner = _expand_ranges(lo, hi)
    beams, sectors = [order[pos]], [owner]
    wraps = np.flatnonzero(end >= turn)
    if wraps.size:
        hi = np.searchsorted(sorted_rel, end[wraps] - turn, side="right")
        pos, owner = _expand_ranges(np.zeros_like(hi), hi)
        beams.append(order[pos])
        sectors.append(wraps[owner])
    return np.concatenate(beams), np.concatenate(sectors)


def cast_circles(origin: np.ndarray, angles: np.ndarray, centres: np.ndarray, radius: float,
                 range_max: float, trig: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Distance along each beam to the first circle it enters [m], `inf` where none within range_max.

    origin: (2,) [m]; angles: (n,) world-frame beam angles [rad], any order; centres: (K, 2) [m].
    A beam starting inside a circle reads 0. trig: (cos, sin) of `angles` when the caller has them.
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
    # Per-axis arrays, trig per beam then gathered: on this machine a gather is ~10x cheaper than cos().
    cos, sin = trig if trig is not None else (np.cos(angles), np.sin(angles))
    dx, dy = cos[beam_idx], sin[beam_idx]
    fx, fy = -rel[circle_idx, 0], -rel[circle_idx, 1]  # origin - centre
    b = fx * dx + fy * dy
    c = (fx * fx + fy * fy) - radius**2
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
               range_max: float, trig: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Distance along each beam to the first wall box it enters [m], `inf` where none within range_max.

    walls: (M, 2, 2) segments [m]; each is a box of the segment's length and `thickness` across.
    trig: (cos, sin) of `angles` when the caller has them.
    """
    n = angles.shape[0]
    if walls.shape[0] == 0 or n == 0:
        return np.full(n, np.inf)
    cos, sin = trig if trig is not None else (np.cos(angles), np.sin(angles))
    return cast_box_frames(origin, cos, sin, box_frames(walls, thickness), range_max)


def box_frames(walls: np.ndarray, thickness: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Wall segments (M, 2, 2) [m] as boxes: centres, unit x axes (along), unit y axes (across), half-extents."""
    p0, p1 = walls[:, 0, :], walls[:, 1, :]
    along = p1 - p0
    length = np.hypot(along[:, 0], along[:, 1])
    ux = along / np.maximum(length, _TINY)[:, None]
    uy = np.stack([-ux[:, 1], ux[:, 0]], axis=1)
    half = np.stack([length / 2.0, np.full_like(length, thickness / 2.0)], axis=1)
    return (p0 + p1) / 2.0, ux, uy, half


def cast_box_frames(origin: np.ndarray, cos: np.ndarray, sin: np.ndarray,
                    frames: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray], range_max: float) -> np.ndarray:
    """cast_boxes on beams given by (cos, sin) of their angles and boxes given by box_frames (M >= 1)."""
    centre, ux, uy, half = frames
    rel = origin - centre  # (M, 2)
    cos, sin = cos[None, :], sin[None, :]
    # Slab method per box axis, arrays laid out (M, n): reductions over a short last axis cost ~20x more.
    t_near = t_far = None
    for axis_dir, h in ((ux, half[:, 0]), (uy, half[:, 1])):
        o = (rel[:, 0] * axis_dir[:, 0] + rel[:, 1] * axis_dir[:, 1])[:, None]  # origin in the box frame
        d = cos * axis_dir[:, 0:1] + sin * axis_dir[:, 1:2]  # beam direction in the box frame, (M, n)
        d = np.where(np.abs(d) < _TINY, _TINY, d)
        t1 = (-h[:, None] - o) / d
        t2 = (h[:, None] - o) / d
        lo, hi = np.minimum(t1, t2), np.maximum(t1, t2)
        t_near = lo if t_near is None else np.maximum(t_near, lo)
        t_far = hi if t_far is None else np.minimum(t_far, hi)
    hit = (t_far >= np.maximum(t_near, 0.0)) & (t_near <= range_max)
    t = np.where(hit, np.maximum(t_near, 0.0), np.inf)
    return t.min(axis=0)


class WorldCaster:
    """cast_world for one WorldGeometry, with the per-world arrays (cylinder centres, wall box frames) made once:
    the LiDAR casts every control cycle."""

    def __init__(self, geometry: WorldGeometry) -> None:
        self.centres = np.asarray(geometry.cylinders, dtype=float).reshape(-1, 2)
        self.radius = float(geometry.cylinder_radius)
        walls = np.asarray(geometry.walls, dtype=float).reshape(-1, 2, 2)
        self.frames = box_frames(walls, geometry.wall_thickness) if walls.shape[0] else None

    def __call__(self, origin: np.ndarray, angles: np.ndarray, range_max: float,
                 circles: tuple[np.ndarray, float] | None = None) -> np.ndarray:
        """Exact range to the first obstacle along each world-frame beam [m]; inf = no hit. circles: (centres
        (K, 2) [m], radius [m]) of more cylinders (the movers), cast with the world's in one pass when their
        radius is the world's (a beam's range is the least over the circles either way)."""
        origin = np.asarray(origin, dtype=float)
        angles = np.asarray(angles, dtype=float)
        trig = (np.cos(angles), np.sin(angles))
        centres, more = self.centres, None
        if circles is not None and circles[0].shape[0]:
            if circles[1] == self.radius:
                centres = np.concatenate([centres, np.asarray(circles[0], dtype=float).reshape(-1, 2)])
            else:
                more = circles
        ranges = cast_circles(origin, angles, centres, self.radius, range_max, trig)
        if more is not None:
            ranges = np.minimum(ranges, cast_circles(origin, angles, more[0], more[1], range_max, trig))
        if self.frames is not None and angles.shape[0]:
            ranges = np.minimum(ranges, cast_box_frames(origin, *trig, self.frames, range_max))
        return ranges


def cast_world(origin: np.ndarray, angles: np.ndarray, geometry: WorldGeometry,
               range_max: float) -> np.ndarray:
    """Exact range to the first obstacle (cylinder or wall) along each world-frame beam [m]; inf = no hit."""
    return WorldCaster(geometry)(origin, angles, range_max)
