"""Time one replan of the receding-horizon planner on a BARN-sized sensed grid (100 x 300 cells at 0.05 m).

Run: .venv/bin/python bench/planner.py [n_replans]
Random cylinders (fixed seed) over x in [-2, 2], y in [1, 9] m; start (0, 0) heading +y, goal (0, 13) beyond the
map. Prints the split (grid build / search / smoothing + timing) and ends with one JSON line. Timings on a shared
machine are noisy.
"""

from __future__ import annotations

import json
import math
import sys
import time

import numpy as np

from cbfsac_cli.config import load_config
from cbfsac_cli.planning.planner import GridView, Planner
from cbfsac_cli.planning.search import nearest_free, search_path
from cbfsac_cli.runtime.params import planner_params

PARAMS = planner_params(load_config())  # the shipped defaults (configs/default.toml)


def _grid(rng: np.random.Generator, res: float = 0.05) -> GridView:
    origin = np.array([-2.5, -1.0])
    xs = origin[0] + (np.arange(100) + 0.5) * res
    ys = origin[1] + (np.arange(300) + 0.5) * res
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    occupied = np.zeros((100, 300), dtype=bool)
    for cx, cy in rng.uniform([-2.0, 1.0], [2.0, 9.0], size=(30, 2)):
        occupied |= (X - cx) ** 2 + (Y - cy) ** 2 <= 0.15**2
    return GridView(occupied=occupied, origin=origin, resolution=res)


def _ms(fn, n: int) -> np.ndarray:
    out = np.empty(n)
    for k in range(n):
        t0 = time.perf_counter()
        fn()
        out[k] = (time.perf_counter() - t0) * 1e3
    return out


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 30
    grid = _grid(np.random.default_rng(0))
    state = np.array([0.0, 0.0, math.pi / 2, 0.0])
    planner = Planner(PARAMS, np.array([0.0, 13.0]))
    planner.update(state, grid, 0.0)  # warm-up
    full = _ms(lambda: planner._plan(state, planner._search_grid(grid), 0.0), n)
    build = _ms(lambda: planner._search_grid(grid), n)
    sg = planner._search_grid(grid)
    start, goal = nearest_free(sg, sg.to_cell(state[:2])), nearest_free(sg, sg.to_cell(planner.goal))
    search = _ms(lambda: search_path(sg, start, goal), n)
    check = _ms(lambda: planner.update(state, grid, 0.1), n)  # no replan due: grid build + collision check
    figures = {
        "replan_median_ms": round(float(np.median(full)), 2),
        "replan_p90_ms": round(float(np.percentile(full, 90)), 2),
        "grid_build_median_ms": round(float(np.median(build)), 2),
        "search_median_ms": round(float(np.median(search)), 2),
        "no_replan_cycle_median_ms": round(float(np.median(check)), 2),
    }
    for key, value in figures.items():
        print(f"{key:28s} {value:8.2f}")
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
