"""What every low-level controller (PD, MPC, DWA) gets each control cycle and answers with, and the interface it
offers the episode loop (runtime.episode.loop): Perception in, ControlStep out.

The PD and MPC trackers live in control.trackers, the DWA baseline in the dwa package; the loop knows only this.
Nothing here comes from the simulator: a Perception is built from the estimated pose and the sensed map.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from cbfsac_cli.geometry.field import DistanceField
from cbfsac_cli.planning.trajectory import Trajectory


@dataclass(frozen=True)
class ScanPoints:
    """One LiDAR scan as costmap_2d's obstacle layer receives it (laser_geometry's cloud): the sensor's position
    origin (2,) [m] and the end points (n, 2) [m] of the beams that returned (no-return beams are dropped)."""

    origin: np.ndarray
    points: np.ndarray


@dataclass(frozen=True)
class SensedMap:
    """What the costmaps are built from: occupied (nx, ny) sensed obstacles, closed (nx, ny) cells beyond the
    arena (a static layer: never cleared), origin (2,) of cell (0, 0) [m], resolution [m]; scan: this cycle's
    scan, for an obstacle layer of the costmaps' own (None: not given)."""

    occupied: np.ndarray
    closed: np.ndarray
    origin: np.ndarray
    resolution: float
    scan: ScanPoints | None = None


@dataclass(frozen=True)
class Perception:
    """What the loop knows this cycle. x: [x, y, theta, v] measured; field: ESDF of the sensed map;
    d_o, grad (2,), h: ZCBF inputs at x; lf, lg (2,): Lie derivatives of h; traj: the planner's r(t; t0);
    t: simulated time [s]; goal: (2,) [m]; sensed: the sensed occupancy the DWA's costmaps are built from."""

    x: np.ndarray
    field: DistanceField
    d_o: float
    grad: np.ndarray
    h: float
    lf: float
    lg: np.ndarray
    traj: Trajectory
    t: float
    goal: np.ndarray
    sensed: SensedMap | None = None


@dataclass(frozen=True)
class ControlStep:
    """u: input to apply [a, omega]; intervened: the ZCBF changed u_Lambda; infeasible: the barrier could not
    be met (fallback or slack used); fallback: the solver fell back; solve_ms: controller/filter time [ms];
    cbf_constraint: L_f h + L_g h u + alpha h at the applied u [m/s] (the one-step certificate of the PD and the
    MPC: (h(x_k+1) - target) / dt on the prediction model; an uncertified MPC: minus the first stage's slack);
    cbf_constraint_wanted: the same condition at u_Lambda, the input the controller wanted before the barrier
    [m/s] (reward.psi_input = "wanted"; nan where no barrier acts); v_floor: the least speed this step may reach
    [m/s] where it is below robot.v_min (a deadlock manoeuvre backing up), else None; manoeuvre: a deadlock
    manoeuvre, not the tracker under alpha, chose u (the reward does not charge psi's condition then)."""

    u: np.ndarray
    intervened: bool = False
    infeasible: bool = False
    fallback: bool = False
    solve_ms: float = float("nan")
    cbf_constraint: float = float("nan")
    cbf_constraint_wanted: float = float("nan")
    v_floor: float | None = None
    manoeuvre: bool = False


class Controller(Protocol):
    name: str

    def reset(self) -> None: ...

    def nominal(self, p: Perception) -> np.ndarray: ...

    def act(self, p: Perception, u_nominal: np.ndarray, alpha: float | None) -> ControlStep: ...
