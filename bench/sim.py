"""Sim + sensing throughput on a BARN world: physics steps/s, ms per scan, per map+ESDF update, per cycle.

    .venv/bin/python bench/sim.py [--cycles 150] [--rounds 3] [--world 1]

Runs on the same world and commands: `ideal` (the true pose, no latency, the nominal robot, no movers) and
`realism` (the shipped realism profile: the pose estimate, robot.latency_s, the model spread, and the dynamic
family's movers.dynamic_count movers), two simulators taking turns of BLOCK cycles (a slow spell of a shared
core then falls on both), for --rounds rounds; each figure is the median over the rounds, and the JSON holds both and
their ratio.

One "cycle" = the physics steps of one 0.1 s control cycle + contact checks + a 720-beam scan + true
clearance (JackalSim.step), then the occupancy update and the incremental ESDF (what the runtime does each
cycle; a full distance transform only on the first scans after a reset, counted as esdf_full_rebuilds).
Timings are wall-clock on whatever machine runs it (shared cores make them noisy: take the medians).
Prints a table, then ONE line of JSON.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import pybullet as p

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cbfsac_cli.config import load_config  # noqa: E402
from cbfsac_cli.geometry.esdf import IncrementalEsdf, esdf_from_occupied  # noqa: E402
from cbfsac_cli.geometry.occupancy import MapParams, OccupancyGrid  # noqa: E402
from cbfsac_cli.geometry.world import WorldGeometry  # noqa: E402
from cbfsac_cli.runtime import params  # noqa: E402
from cbfsac_cli.sim.env import IDEAL, JackalSim, Realism, SimParams  # noqa: E402
from cbfsac_cli.sim.lidar import LidarParams  # noqa: E402
from cbfsac_cli.sim.robot import RobotProfile  # noqa: E402

# The values of configs/default.toml (kept explicit: the bench takes no config).
JACKAL = RobotProfile(
    name="jackal", length=0.508, width=0.430, height=0.250, ground_clearance=0.065, mass=17.0,
    wheel_radius=0.098, track=0.376, wheelbase=0.262, v_min=0.0, v_max=2.0, a_max=3.0, omega_max=1.8,
    wheel_torque_limit=3.0, effective_track_factor=1.04, omega_accel_max=25.0,
)
LIDAR = LidarParams(fov_deg=270.0, beams=720, range_min=0.1, range_max=30.0, noise_std=0.0, mount_x=0.12,
                    mount_z=0.30)
SIM = SimParams(control_hz=10.0, physics_hz=100.0, solver_iterations=40, timeout_s=100.0, success_radius=1.0)
MAP = MapParams(resolution=0.05, margin=1.0, esdf_max_distance=2.0)
GRIDS = Path("/work/shared/barn/grid_files")
#: Cycles a simulator runs before the other takes its turn: long enough that each keeps its caches warm (turns of
#: one cycle made both ~15 % slower), short enough (~0.1 s) that a slow spell of a shared core falls on both.
BLOCK = 25


def load_world(index: int) -> tuple[WorldGeometry, str]:
    """BARN world `index` when the data is here, else a random 150-cylinder corridor."""
    path = GRIDS / f"grid_{index}.npy"
    if path.is_file():
        from cbfsac_cli.geometry.barn import world_geometry

        return world_geometry(np.load(path)), f"barn:{index}"
    rng = np.random.default_rng(index)
    xy = rng.uniform([-4.4, 5.2], [-0.1, 9.5], size=(150, 2))
    walls = np.array([[[-4.5, 0.0], [-4.5, 9.6]], [[0.0, 0.0], [0.0, 9.6]], [[-4.5, 0.0], [0.0, 0.0]]])
    world = WorldGeometry(cylinders=xy, cylinder_radius=0.075, cylinder_height=1.0, walls=walls,
                          wall_thickness=0.15, start=(-2.25, 3.0, math.pi / 2), goal=(-2.25, 13.0),
                          bounds=(-4.5, 0.0, 0.0, 13.0))
    return world, "random150"


def _ms(samples: list[float]) -> float:
    return 1e3 * statistics.median(samples)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, default=150)
    parser.add_argument("--rounds", type=int, default=3, help="rounds of --cycles cycles each (medians over them)")
    parser.add_argument("--world", type=int, default=1)
    parser.add_argument("--noise", type=float, default=None,
                        help="LiDAR range noise [m] (default: sensor.noise_std of the shipped config)")
    args = parser.parse_args()
    world, name = load_world(args.world)
    cfg = load_config()
    noise = cfg.sensor.noise_std if args.noise is None else args.noise
    movers = params.mover_params(cfg, cfg.movers.dynamic_count)
    warm_up()
    rounds: dict[str, list[dict[str, float]]] = {"ideal": [], "realism": []}
    for _ in range(args.rounds):
        runs = {"ideal": Cycles(world, noise, IDEAL, None),
                "realism": Cycles(world, noise, params.realism(cfg), movers)}
        for start in range(0, args.cycles, BLOCK):  # in turns of BLOCK cycles, each first in turn
            for kind in (("ideal", "realism") if start // BLOCK % 2 else ("realism", "ideal")):
                for k in range(start, min(start + BLOCK, args.cycles)):
                    runs[kind].cycle(k)
        for kind, run in runs.items():
            rounds[kind].append(run.figures())
    medians = {kind: {key: statistics.median(r[key] for r in results) for key in results[0]}
               for kind, results in rounds.items()}
    figures: dict[str, object] = {"world": name, "lidar_noise_m": noise, "cycles": args.cycles,
                                  "rounds": args.rounds, "physics_hz": SIM.physics_hz, "movers": movers.count}
    for key in medians["ideal"]:
        ideal, real = medians["ideal"][key], medians["realism"][key]
        print(f"{key:>24}: ideal {ideal:>9}  realism {real:>9}  ratio {real / ideal if ideal else math.nan:.3f}")
        figures[key] = {"ideal": ideal, "realism": real, "ratio": round(real / ideal, 3) if ideal else None}
    print(json.dumps(figures))


def warm_up() -> None:
    """Load the ESDF's compiled kernels (once per process, ~1 s) before anything is timed."""
    esdf = IncrementalEsdf((50, 50), np.zeros(2), MAP.resolution, MAP.esdf_max_distance)
    occupied = np.zeros((50, 50), dtype=bool)
    occupied[25, 25] = True
    esdf.update(occupied)
    occupied[25, 25], occupied[10, 10] = False, True
    esdf.update(occupied)
    esdf_from_occupied(occupied, np.zeros(2), MAP.resolution, MAP.esdf_max_distance)


class Cycles:
    """One simulator under `realism` with `movers` (MoverParams or None), timed a cycle at a time (`cycle`), so
    that two of them can take turns; `figures` gives the timings so far."""

    def __init__(self, world: WorldGeometry, noise: float, realism: Realism, movers: object) -> None:
        self.world, self.movers = world, movers
        self.sim = JackalSim(world, JACKAL, dataclasses.replace(LIDAR, noise_std=noise), SIM, realism)
        self._noise_rng = np.random.default_rng(0)  # for the separately timed scans
        self.resets = self.rebuilds = 0
        self.times: dict[str, list[float]] = {"step": [], "scan": [], "map": [], "esdf": [], "cycle": []}
        self.obs = self.sim.reset(0, self.movers, "bench")
        self.grid, self.esdf = self._new_map()

    def _new_map(self) -> tuple[OccupancyGrid, IncrementalEsdf]:
        grid = OccupancyGrid(self.world.bounds, MAP.resolution, MAP.margin)
        return grid, IncrementalEsdf(grid.shape, grid.origin, grid.resolution, MAP.esdf_max_distance)

    def _restart(self) -> None:  # not timed
        self.rebuilds += self.esdf.rebuilds
        self.obs = self.sim.reset(0, self.movers, "bench")
        self.grid, self.esdf = self._new_map()
        self.resets += 1

    def cycle(self, k: int) -> None:
        """Cycle k: weave forward at ~0.8 m/s through the open 2 m before the obstacle field; restart before it."""
        u = np.array([0.8 - self.obs.state.v if k % 25 else 0.0, 0.5 * math.sin(0.3 * k)])
        t0 = time.perf_counter()
        res = self.obs = self.sim.step(u)
        t1 = time.perf_counter()
        self.grid.update(res.scan.origin, res.scan.world_angles, res.scan.ranges, res.scan.range_max)
        t2 = time.perf_counter()
        self.esdf.update(self.grid.occupied).sample(res.state.x, res.state.y)
        t3 = time.perf_counter()
        self.sim.lidar.scan(res.state.pose, self._noise_rng)
        t4 = time.perf_counter()
        for key, dt in zip(("step", "map", "esdf", "cycle", "scan"), (t1 - t0, t2 - t1, t3 - t2, t3 - t0, t4 - t3),
                           strict=True):
            self.times[key].append(dt)
        if res.status.value != "running" or res.state.y > self.world.start[1] + 1.8:
            self._restart()

    def figures(self) -> dict[str, float]:
        """The timings so far, then bare physics steps/s (stepSimulation alone, the robot rolling in the open);
        closes the simulator."""
        self.sim.step(np.array([0.8, 0.3]))
        client = self.sim._client  # bench only: reaching into the sim to time the raw step
        n_raw = 2400
        t0 = time.perf_counter()
        for _ in range(n_raw):
            p.stepSimulation(physicsClientId=client)
        steps_per_s = n_raw / (time.perf_counter() - t0)
        self.sim.close()
        t = self.times
        return {
            "resets": self.resets,
            "physics_steps_per_s": round(steps_per_s),
            "ms_per_sim_step_cycle": round(_ms(t["step"]), 3),
            "ms_per_scan": round(_ms(t["scan"]), 3),
            "ms_per_map_update": round(_ms(t["map"]), 3),
            "ms_per_esdf": round(_ms(t["esdf"]), 3),
            "ms_per_esdf_mean": round(1e3 * statistics.fmean(t["esdf"]), 3),
            "esdf_full_rebuilds": self.rebuilds + self.esdf.rebuilds,
            "ms_per_map_and_esdf": round(_ms(t["map"]) + _ms(t["esdf"]), 3),
            "ms_per_full_cycle": round(_ms(t["cycle"]), 3),
            "real_time_factor": round(0.1 / statistics.median(t["cycle"]), 1),
        }


if __name__ == "__main__":
    main()
