"""How long does the sensed map keep the cells a moving obstacle left? (and do static cylinders stay put?)

    .venv/bin/python scripts/vacated_cells.py [--set NAME=VALUE ...] [--warm 1.0] [--seed 0] [--quick]

A sensor (720 beams over 270 degrees, 10 Hz, range_max 30 m, N(0, 0.01^2) m range noise) watches a mover
(cylinder, radius 0.075 m) cross its route along x at speed v, on the line y = Y_LINE, at distance d ahead.
Behind the line: a wall 1 m further (`wall`), two staggered rows of BARN cylinders 0.8 / 1.25 m further
(`cylinders`), or nothing within range (`none`: the beams through the vacated cells are no-return beams).
Sensor modes: `rest` (d ahead, heading +y), `moving` (1 m/s along +y, d ahead when the mover crosses its
heading, stopping 0.5 m short of the line), `turn` (at rest until the mover crosses its heading, then turning
in place at 1.8 rad/s by 180 degrees: the trail leaves the field of view). Before the mover appears the sensor
scans for --warm s with the line empty, so the cells it will cross are already seen free (0: never seen).

Per case, over the cells of the line window (|x| <= 2 m, |y - Y_LINE| <= 0.25 m) that were ever OCCUPIED:
how long each stays occupied after it is vacated (the later of its last hit and the last scan at which the
mover's disc still overlapped it) [s]: median, 95th percentile, max over the cells that cleared, and how many
never clear within 10 s. `seen` is the share of scans (mover centre within |x| <= 2 m) at which some cell
within one cell of the mover's disc is occupied: the mover is on the map at all.

The static check (`static`): a seeded field of BARN cylinders ahead of a sensor at rest or driving at 1 m/s,
150 noisy scans; per scan, the cells of cylinders 0.3-3 m ahead and hit that scan that turned from occupied
to not (lost), and whether the cell of a cylinder's face centre (the surface point nearest the sensor) is
off the map while the cylinder is hit (face misses).

--set overrides constants of cbfsac_cli.geometry.occupancy (e.g. --set L_CLAMP=3.5) to compare settings in
one tree. Pure numpy, the real OccupancyGrid and the exact ray cast. Prints tables, then ONE line of JSON.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cbfsac_cli.geometry import occupancy  # noqa: E402
from cbfsac_cli.geometry.esdf import esdf_from_occupied  # noqa: E402
from cbfsac_cli.geometry.occupancy import OccupancyGrid  # noqa: E402
from cbfsac_cli.geometry.raycast import WorldCaster, beam_angles, cast_circles  # noqa: E402
from cbfsac_cli.geometry.world import WorldGeometry  # noqa: E402

RES = 0.05  # m, the shipped map resolution
MARGIN = 1.0  # m
RANGE_MAX = 30.0  # m
RANGE_MIN = 0.1  # m
HZ = 10.0  # scans per second
NOISE = 0.01  # m, range noise (configs/default.toml sensor.noise_std)
RADIUS = 0.075  # m, mover and BARN cylinder radius
Y_LINE = 4.0  # m, the line of the crossings
Y_BESIDE = 2.0  # m, the sensor's y in the `beside` cases
BOUNDS = (-6.0, -6.0, 6.0, 8.0)  # m, map extent (before MARGIN)
X_START = -2.5  # m, the mover's x when it appears (then +v t)
X_WINDOW = 2.0  # m, cells with |x| <= this on the line are measured
Y_WINDOW = 0.25  # m
HORIZON = 10.0  # s, a cell not cleared this long after it was vacated counts as `never`
TURN_RATE = 1.8  # rad/s, the Jackal's omega_max
STOP_SHORT = 0.5  # m, the moving sensor stops this far before the line
SPEED_MOVING = 1.0  # m/s


@dataclass(frozen=True)
class Case:
    """One pass of the mover: sensor mode, background, mover speed [m/s], distance [m] of its path (ahead of the
    sensor for crossings, beside it for `beside`)."""

    sensor: str
    background: str
    speed: float
    distance: float

    def path(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(P, u, n): the mover is at P [m] at t_mid, moves along unit u, and n points away from the sensor."""
        if self.sensor == "beside":  # from ahead to behind, `distance` to the sensor's right
            return np.array([self.distance, Y_BESIDE]), np.array([0.0, -1.0]), np.array([1.0, 0.0])
        return np.array([0.0, Y_LINE]), np.array([1.0, 0.0]), np.array([0.0, 1.0])


def background(case: Case) -> WorldGeometry:
    """The static world behind the mover's path (none / wall / cylinders), parallel to it."""
    p, u, n = case.path()
    cyl = np.zeros((0, 2))
    walls = np.zeros((0, 2, 2))
    if case.background == "wall":
        walls = np.array([[p + 1.0 * n - 6.0 * u, p + 1.0 * n + 6.0 * u]])
    elif case.background == "cylinders":
        s = np.arange(-3.0, 3.01, 0.5)[:, None]
        cyl = np.concatenate([p + 0.8 * n + s * u, p + 1.25 * n + (s + 0.25) * u])
    return WorldGeometry(cylinders=cyl, cylinder_radius=RADIUS, cylinder_height=1.0, walls=walls,
                         wall_thickness=0.15, start=(0.0, 0.0, math.pi / 2), goal=(0.0, 7.0), bounds=BOUNDS)


def scan(caster: WorldCaster, origin: np.ndarray, angles: np.ndarray, mover: np.ndarray | None,
         rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(noisy, exact) ranges [m]: noisy as the simulated LiDAR gives them (noise on returns, clipped to
    [RANGE_MIN, RANGE_MAX]), exact without noise; RANGE_MAX = no return."""
    exact = caster(origin, angles, RANGE_MAX)
    if mover is not None:
        exact = np.minimum(exact, cast_circles(origin, angles, mover[None], RADIUS, RANGE_MAX))
    exact = np.minimum(exact, RANGE_MAX)
    hit = exact < RANGE_MAX
    ranges = np.where(hit, exact + rng.normal(0.0, NOISE, exact.shape), exact)
    return np.clip(ranges, RANGE_MIN, RANGE_MAX), exact


def sensor_pose(case: Case, t: float, t_mid: float) -> tuple[np.ndarray, float]:
    """Sensor position (2,) [m] and heading [rad] at time t [s]; the mover passes P at t_mid [s]."""
    if case.sensor == "beside":
        return np.array([0.0, Y_BESIDE]), math.pi / 2
    y_rest = Y_LINE - case.distance
    if case.sensor == "moving":
        y = min(y_rest + SPEED_MOVING * (t - t_mid), Y_LINE - STOP_SHORT)
        return np.array([0.0, y]), math.pi / 2
    if case.sensor == "turn":
        turned = min(max(t - t_mid, 0.0) * TURN_RATE, math.pi)
        return np.array([0.0, y_rest]), math.pi / 2 + turned
    return np.array([0.0, y_rest]), math.pi / 2


def run_case(case: Case, warm: float, seed: int) -> dict:
    """Simulate one pass; per-cell vacate-to-clear times [s] and the mover's visibility."""
    rng = np.random.default_rng(seed)
    caster = WorldCaster(background(case))
    grid = OccupancyGrid(BOUNDS, RES, MARGIN)
    rel = beam_angles(270.0, 720)
    p, u, n = case.path()
    # The window: cells within Y_WINDOW of the path, measured where |along| <= X_WINDOW.
    corners = np.array([p + a * u + c * n for a in (-X_WINDOW - 0.3, X_WINDOW + 0.3) for c in (-Y_WINDOW, Y_WINDOW)])
    (i0, j0), (i1, j1) = (np.floor((corners.min(0) - grid.origin) / RES).astype(int),
                          np.ceil((corners.max(0) - grid.origin) / RES).astype(int))
    ii, jj = np.meshgrid(np.arange(i0, i1), np.arange(j0, j1), indexing="ij")
    centres = grid.cell_centres(ii.ravel(), jj.ravel())
    along, across = (centres - p) @ u, (centres - p) @ n
    measured = (np.abs(along) <= X_WINDOW) & (np.abs(across) <= Y_WINDOW)
    dt = 1.0 / HZ
    t_cross = (2.0 * -X_START) / case.speed  # s, mover from X_START to -X_START along u
    t_mid = warm + (-X_START) / case.speed
    steps = int(round((warm + t_cross + HORIZON + 0.5) * HZ))
    m = centres.shape[0]
    last_hit = np.full(m, -np.inf)
    last_overlap = np.full(m, -np.inf)
    occ_hist = np.zeros((steps, m), dtype=bool)
    seen, in_window = 0, 0
    for k in range(steps):
        t = k * dt
        s_along = X_START + case.speed * (t - warm)
        mover = None if t < warm else p + s_along * u
        origin, heading = sensor_pose(case, t, t_mid)
        angles = rel + heading
        ranges, _ = scan(caster, origin, angles, mover, rng)
        grid.update(origin, angles, ranges, RANGE_MAX)
        occ = grid.occupied[i0:i1, j0:j1].ravel()
        occ_hist[k] = occ
        hit = ranges < RANGE_MAX
        ends = origin + ranges[hit, None] * np.stack([np.cos(angles[hit]), np.sin(angles[hit])], 1)
        hi, hj, inside = grid.cell_index(ends)
        sel = inside & (hi >= i0) & (hi < i1) & (hj >= j0) & (hj < j1)
        last_hit[(hi[sel] - i0) * (j1 - j0) + (hj[sel] - j0)] = t
        if mover is not None:
            gap = np.maximum(np.abs(centres - mover) - RES / 2.0, 0.0)
            dist = np.hypot(gap[:, 0], gap[:, 1])
            last_overlap[dist <= RADIUS] = t
            if abs(s_along) <= X_WINDOW:
                in_window += 1
                seen += bool(np.any(occ & (dist <= RADIUS + RES)))
    ever = occ_hist.any(axis=0) & measured
    times = np.arange(steps) * dt
    durations, never = [], 0
    for c in np.flatnonzero(ever):
        vacated = max(last_hit[c], last_overlap[c])
        after = times >= vacated - 1e-9
        free_after = np.flatnonzero(after & ~occ_hist[:, c])
        # After its last hit a cell's log-odds only falls: the first free scan is final.
        if free_after.shape[0] and times[free_after[0]] - vacated <= HORIZON + 1e-9:
            durations.append(times[free_after[0]] - vacated)
        else:
            never += 1
    d = np.array(durations)
    return {
        "case": f"{case.sensor}/{case.background}/v{case.speed:g}/d{case.distance:g}",
        "cells": int(ever.sum()),
        "median_s": round(float(np.median(d)), 2) if d.size else None,
        "p95_s": round(float(np.percentile(d, 95)), 2) if d.size else None,
        "max_s": round(float(d.max()), 2) if d.size else None,
        "never": never,
        "seen": round(seen / max(in_window, 1), 2),
        "durations": [round(float(x), 2) for x in d],
    }


def static_check(mode: str, seed: int, scans: int = 150) -> dict:
    """A field of static cylinders ahead of a sensor at `mode` (rest / moving); lost cells and face misses."""
    rng = np.random.default_rng(seed)
    centres: list[np.ndarray] = []
    while len(centres) < 45:  # BARN-like spacing: centres at least 0.45 m apart
        c = rng.uniform([-3.0, -2.5], [3.0, 6.5])
        if abs(c[0]) > 0.4 and all(np.hypot(*(c - o)) >= 0.45 for o in centres):  # a 0.8 m lane for the sensor
            centres.append(c)
    cyl = np.array(centres)
    world = WorldGeometry(cylinders=cyl, cylinder_radius=RADIUS, cylinder_height=1.0, walls=np.zeros((0, 2, 2)),
                          wall_thickness=0.15, start=(0.0, 0.0, math.pi / 2), goal=(0.0, 7.0), bounds=BOUNDS)
    caster = WorldCaster(world)
    grid = OccupancyGrid(BOUNDS, RES, MARGIN)
    rel = beam_angles(270.0, 720)
    # Cells of each cylinder: centre within RADIUS + one cell of its centre.
    gi, gj = np.meshgrid(np.arange(grid.shape[0]), np.arange(grid.shape[1]), indexing="ij")
    cell_xy = grid.cell_centres(gi.ravel(), gj.ravel())
    owner = np.full(cell_xy.shape[0], -1)
    for q, c in enumerate(cyl):
        owner[np.hypot(*(cell_xy - c).T) <= RADIUS + RES] = q
    cyl_cells = np.flatnonzero(owner >= 0)
    lost, flips_checked, face_miss, face_checked, uncovered, surface = 0, 0, 0, 0, 0, 0
    hit_scans = np.zeros(cyl.shape[0], dtype=int)
    prev = None
    probes = np.full((cyl.shape[0], 2), np.nan)  # per cylinder: 0.3 m off its surface toward the sensor [m]
    last_d = np.full(cyl.shape[0], np.nan)  # d_o at the probe on the previous scan it was watched [m]
    jumps, worst_jump, worst_over = 0, 0.0, -np.inf
    for k in range(scans):
        y = -3.0 + (SPEED_MOVING * k / HZ if mode == "moving" else 0.0)
        origin = np.array([0.0, y])
        angles = rel + math.pi / 2
        ranges, exact = scan(caster, origin, angles, None, rng)
        grid.update(origin, angles, ranges, RANGE_MAX)
        occ = grid.occupied.reshape(-1)[cyl_cells]
        # Which cylinder each beam's exact end point lies on (-1: none within a cell of its surface).
        hit = exact < RANGE_MAX
        ends = origin + exact[:, None] * np.stack([np.cos(angles), np.sin(angles)], 1)
        bi, bj, inside = grid.cell_index(ends)
        on = hit & inside
        beam_owner = np.full(angles.shape[0], -1)
        beam_owner[on] = owner[bi[on] * grid.shape[1] + bj[on]]
        rel_c = cyl - origin
        dist = np.hypot(rel_c[:, 0], rel_c[:, 1])
        ahead = (rel_c[:, 1] > 0.0) & (dist - RADIUS >= 0.3) & (dist - RADIUS <= 3.0)
        now = np.zeros(cyl.shape[0], dtype=bool)
        now[beam_owner[beam_owner >= 0]] = True
        hit_scans += now
        watch = ahead & now & (hit_scans >= 3)  # seen this scan and for at least 3 scans before
        if prev is not None:
            mask = watch[owner[cyl_cells]]
            lost += int(np.sum(prev & ~occ & mask))
            flips_checked += int(np.sum(mask))
        on_watched = watch[np.maximum(beam_owner, 0)] & (beam_owner >= 0)
        occ_xy = grid.cell_centres(*np.nonzero(grid.occupied))
        if occ_xy.shape[0] and on_watched.any():
            gap, _ = cKDTree(occ_xy).query(ends[on_watched])
            uncovered += int(np.sum(gap > RES))
        surface += int(on_watched.sum())
        for q in np.flatnonzero(watch):
            beams = np.flatnonzero(beam_owner == q)
            face = ends[beams[beams.shape[0] // 2]]  # the middle beam on it: its visible face's centre
            fi, fj, _ = grid.cell_index(face[None])
            face_checked += 1
            face_miss += int(not grid.occupied[fi[0], fj[0]])
        prev = occ
        # d_o (the ESDF the barrier reads) 0.3 m in front of each watched cylinder: scan-to-scan jumps, and
        # how far it exceeds the true clearance (0.3 m): a vanishing surface reads as a larger d_o.
        new = watch & np.isnan(probes[:, 0])
        probes[new] = cyl[new] - (RADIUS + 0.3) * rel_c[new] / dist[new, None]
        field = esdf_from_occupied(grid.occupied, grid.origin, RES, 2.0)
        d_now = np.full(cyl.shape[0], np.nan)
        d_now[watch] = field.distance(probes[watch])
        both = watch & np.isfinite(last_d)
        step = np.abs(d_now[both] - last_d[both])
        jumps += int(np.sum(step > 0.01))
        worst_jump = max(worst_jump, float(step.max(initial=0.0)))
        worst_over = max(worst_over, float(np.max(d_now[watch] - 0.3, initial=-np.inf)))
        last_d = np.where(watch, d_now, np.nan)
    return {"case": f"static/{mode}", "lost_per_scan": round(lost / max(scans - 1, 1), 3),
            "lost_share": round(lost / max(flips_checked, 1), 5), "face_miss": face_miss,
            "face_checked": face_checked, "uncovered": uncovered, "surface_points": surface,
            "d_jumps_1cm": jumps, "d_jump_max_m": round(worst_jump, 4), "d_over_max_m": round(worst_over, 4)}


def _row(r: dict) -> str:
    """One table line of a case's (or a group's) figures."""
    fmt = [("-" if r[k] is None else f"{r[k]:.1f}") for k in ("median_s", "p95_s", "max_s")]
    return f"{r['case']:<26}{r['cells']:>6}{fmt[0]:>8}{fmt[1]:>7}{fmt[2]:>7}{r['never']:>7}{r['seen']:>6.2f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                        help="override a constant of cbfsac_cli.geometry.occupancy")
    parser.add_argument("--warm", type=float, default=1.0, help="seconds of scans of the empty line first [s]")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quick", action="store_true", help="rest/wall, moving/wall and turn/wall only")
    args = parser.parse_args()
    for item in args.set:
        name, value = item.split("=", 1)
        if not hasattr(occupancy, name):
            raise SystemExit(f"occupancy has no constant {name}")
        setattr(occupancy, name, type(getattr(occupancy, name))(float(value)))
    start = time.perf_counter()
    cases = [Case(s, b, v, d) for s in ("rest", "moving") for b in ("wall", "cylinders", "none")
             for v in (0.5, 1.0, 1.5) for d in (1.0, 2.0, 3.0) if not args.quick or b == "wall"]
    cases += [Case("turn", "wall", v, d) for v in (0.5, 1.0, 1.5) for d in (1.0, 2.0, 3.0)]
    cases += [Case("beside", "wall", v, d) for v in (0.5, 1.0, 1.5) for d in (0.5, 1.0)]
    rows = [run_case(c, args.warm, args.seed + n) for n, c in enumerate(cases)]
    statics = [static_check(m, args.seed) for m in ("rest", "moving")]
    header = f"{'case':<26}{'cells':>6}{'median':>8}{'p95':>7}{'max':>7}{'never':>7}{'seen':>6}"
    print(header)
    for r in rows:
        print(_row(r))
    print("\nper sensor mode, pooled over backgrounds, speeds and distances:\n" + header)
    for mode in dict.fromkeys(c.sensor for c in cases):
        group = [r for r, c in zip(rows, cases, strict=True) if c.sensor == mode]
        pooled = np.array([x for r in group for x in r["durations"]])
        print(_row({"case": f"{mode} ({len(group)} cases)", "cells": sum(r["cells"] for r in group),
                    "median_s": float(np.median(pooled)) if pooled.size else None,
                    "p95_s": float(np.percentile(pooled, 95)) if pooled.size else None,
                    "max_s": float(pooled.max()) if pooled.size else None,
                    "never": sum(r["never"] for r in group),
                    "seen": float(np.mean([r["seen"] for r in group]))}))
    for s in statics:
        print(f"{s['case']:<26} lost cells/scan {s['lost_per_scan']:.3f} (share {s['lost_share']:.5f}), "
              f"face misses {s['face_miss']}/{s['face_checked']}, "
              f"surface points > 1 cell from the map {s['uncovered']}/{s['surface_points']}, "
              f"d_o 0.3 m ahead of them: jumps > 1 cm {s['d_jumps_1cm']}, largest jump {s['d_jump_max_m']:.3f} m, "
              f"largest excess over the true 0.3 m {s['d_over_max_m']:+.3f} m")
    for r in rows:
        del r["durations"]
    consts = {k: getattr(occupancy, k) for k in dir(occupancy) if k.isupper() and isinstance(
        getattr(occupancy, k), (int, float))}
    print(json.dumps({"constants": consts, "warm_s": args.warm, "rows": rows, "static": statics,
                      "seconds": round(time.perf_counter() - start, 1)}))


if __name__ == "__main__":
    main()
