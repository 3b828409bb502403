"""How wide is each world's widest route? The largest clearance c such that a point robot keeping at least c from
every obstacle surface can get from the start to the goal (the route's bottleneck), on the true geometry.

    .venv/bin/python scripts/route_width.py [--worlds test] [--resolution 0.02] [--set key=value ...]

A world whose bottleneck is below the barrier's lateral radius (the capsule's or the disc's, plus
zcbf.sensing_margin) has no route inside the safe set C at all: a ZCBF-filtered robot is held there at every alpha
(a deadlock no adaptation removes), however the footprint itself would fit. Rasterises the distance to the
cylinders and walls at --resolution (the answer is within one cell of the true one), then bisects c on the
connectivity of {distance >= c}. Prints one line per world, a summary, then ONE line of JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cbfsac_cli.config import load_config  # noqa: E402
from cbfsac_cli.geometry.barn import world_geometry  # noqa: E402
from cbfsac_cli.geometry.world import WorldGeometry  # noqa: E402
from cbfsac_cli.runtime import worlds as world_runtime  # noqa: E402


def surface_distance(geometry: WorldGeometry, points: np.ndarray) -> np.ndarray:
    """Distance [m] from each point (n, 2) to the nearest obstacle surface (cylinders and wall boxes)."""
    d = np.full(len(points), np.inf)
    if len(geometry.cylinders):
        centre_d, _ = cKDTree(geometry.cylinders).query(points)
        d = np.minimum(d, centre_d - geometry.cylinder_radius)
    for (a, b) in np.asarray(geometry.walls, dtype=float).reshape(-1, 2, 2):
        ab = b - a
        s = np.clip(((points - a) @ ab) / max(float(ab @ ab), 1e-12), 0.0, 1.0)
        d = np.minimum(d, np.linalg.norm(points - (a + s[:, None] * ab), axis=1) - 0.5 * geometry.wall_thickness)
    return d


def route_bottleneck(geometry: WorldGeometry, resolution: float) -> float:
    """The widest start-to-goal route's least clearance [m] (0 where start and goal are not connected)."""
    xmin, ymin, xmax, ymax = geometry.bounds
    xs = np.arange(xmin, xmax + resolution, resolution)
    ys = np.arange(ymin, ymax + resolution, resolution)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    dist = surface_distance(geometry, np.column_stack([gx.ravel(), gy.ravel()])).reshape(gx.shape)

    def cell(p: tuple[float, ...]) -> tuple[int, int]:
        return (int(np.clip(round((p[0] - xmin) / resolution), 0, len(xs) - 1)),
                int(np.clip(round((p[1] - ymin) / resolution), 0, len(ys) - 1)))

    start, goal = cell(geometry.start), cell(geometry.goal)
    lo, hi = 0.0, float(min(dist[start], dist[goal]))
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        labels, _ = ndimage.label(dist >= mid)
        if labels[start] and labels[start] == labels[goal]:
            lo = mid
        else:
            hi = mid
    return lo


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--worlds", default="test", help="world spec (default: the project's 50 test worlds)")
    parser.add_argument("--resolution", type=float, default=0.02, help="raster cell [m]")
    parser.add_argument("--set", action="append", default=[], dest="overrides", metavar="KEY=VALUE")
    args = parser.parse_args()
    cfg = load_config(overrides=args.overrides)
    radius = cfg.barrier_radius
    widths = {w.key: route_bottleneck(world_geometry(w.grid), args.resolution)
              for w in world_runtime.resolve(args.worlds, None)}
    for key, width in sorted(widths.items(), key=lambda kv: kv[1]):
        print(f"{key:12s} bottleneck {width:.3f} m{'  < barrier radius: no route inside C' if width < radius else ''}")
    blocked = sorted(k for k, w in widths.items() if w < radius)
    print(f"{len(blocked)} of {len(widths)} worlds have no route inside C (barrier radius {radius:.3f} m)")
    print(json.dumps({"script": "route_width", "worlds": args.worlds, "barrier_radius": radius,
                      "no_route_inside_c": blocked, "bottleneck_m": {k: round(v, 4) for k, v in widths.items()}}))


if __name__ == "__main__":
    main()
