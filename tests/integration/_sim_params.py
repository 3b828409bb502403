"""Explicit parameters for the sim/geometry tests (configs/default.toml holds the real defaults).

Also a hand-built WorldGeometry and, when the BARN data is present, a real BARN world.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from cbfsac_cli.geometry.occupancy import MapParams
from cbfsac_cli.geometry.world import WorldGeometry
from cbfsac_cli.sim.env import JackalSim, SimParams, Status
from cbfsac_cli.sim.lidar import LidarParams
from cbfsac_cli.sim.robot import RobotProfile

BARN_GRIDS = Path("/work/shared/barn/grid_files")

JACKAL = RobotProfile(
    name="jackal", length=0.508, width=0.430, height=0.250, ground_clearance=0.065, mass=17.0,
    wheel_radius=0.098, track=0.376, wheelbase=0.262, v_min=0.0, v_max=2.0, a_max=3.0, omega_max=1.8,
    wheel_torque_limit=3.0, effective_track_factor=1.04, omega_accel_max=25.0,
)
LIDAR = LidarParams(fov_deg=270.0, beams=720, range_min=0.1, range_max=30.0, noise_std=0.0,
                    mount_x=0.12, mount_z=0.30)
SIM = SimParams(control_hz=10.0, physics_hz=100.0, solver_iterations=40, timeout_s=100.0, success_radius=1.0)
MAP = MapParams(resolution=0.05, margin=1.0, esdf_max_distance=2.0)


def open_world(cylinders: np.ndarray | list, walls: np.ndarray | list | None = None,
               start: tuple[float, float, float] = (0.0, 0.0, math.pi / 2),
               goal: tuple[float, float] = (0.0, 10.0)) -> WorldGeometry:
    """A hand-built world: BARN-sized cylinders (r 0.075 m, h 1 m) and 0.15 m thick walls."""
    cyl = np.asarray(cylinders, dtype=float).reshape(-1, 2)
    wall = np.asarray(walls if walls is not None else [], dtype=float).reshape(-1, 2, 2)
    return WorldGeometry(cylinders=cyl, cylinder_radius=0.075, cylinder_height=1.0, walls=wall,
                         wall_thickness=0.15, start=start, goal=goal, bounds=(-3.0, -2.0, 3.0, 12.0))


def barn_world(index: int = 1) -> WorldGeometry | None:
    """BARN world `index` through geometry/barn.py, or None when the data or the module is absent."""
    path = BARN_GRIDS / f"grid_{index}.npy"
    if not path.is_file():
        return None
    try:
        from cbfsac_cli.geometry.barn import world_geometry
    except ImportError:
        return None
    return world_geometry(np.load(path))


def drive(sim: JackalSim, u: tuple[float, float], cycles: int) -> list:
    """Step `sim` with the constant input u = [a, omega] for up to `cycles` cycles; the StepResults, until the
    episode ends."""
    out = []
    for _ in range(cycles):
        res = sim.step(np.array(u))
        out.append(res)
        if res.status is not Status.RUNNING:
            break
    return out
