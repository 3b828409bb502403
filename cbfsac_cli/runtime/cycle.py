"""The types one control cycle passes between its stages (runtime.episode): what the robot perceives, the paper's
state s_t built from it, the controller's answer, and the interface every controller (PD, MPC, DWA) offers.

The MPC and PD adapters live in runtime.controllers, the DWA's in runtime.dwa_adapter; both import from here.
"""

from __future__ import annotations

from dataclasses import astuple, dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np

from cbfsac_cli.geometry.field import DistanceField
from cbfsac_cli.planning.costmap import SensedMap
from cbfsac_cli.planning.trajectory import Trajectory
from cbfsac_cli.rl.state import build_state

if TYPE_CHECKING:  # the parameter types only: importing the simulator's modules loads PyBullet
    from cbfsac_cli.control.barrier import Barrier
    from cbfsac_cli.geometry.movers import MoverParams
    from cbfsac_cli.geometry.occupancy import MapParams
    from cbfsac_cli.planning.planner import PlannerParams
    from cbfsac_cli.rl.alpha_update import AlphaBounds
    from cbfsac_cli.rl.reward import RewardWeights
    from cbfsac_cli.sim.env import Realism, SimParams
    from cbfsac_cli.sim.lidar import LidarParams
    from cbfsac_cli.sim.robot import RobotProfile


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
    [m/s] where it is below robot.v_min (a deadlock manoeuvre backing up), else None."""

    u: np.ndarray
    intervened: bool = False
    infeasible: bool = False
    fallback: bool = False
    solve_ms: float = float("nan")
    cbf_constraint: float = float("nan")
    cbf_constraint_wanted: float = float("nan")
    v_floor: float | None = None


@dataclass(frozen=True)
class PolicyState:
    """The paper's state s_t (Sec. V-C) by name: theta [rad] (wrapped), v [m/s], u_Lambda = (a [m/s^2], omega
    [rad/s]), d_o [m], gamma_d = atan2 of grad d_o [rad], rho (progress, see reward.progress), alpha (the one in
    force; alpha_max where no ZCBF acts), h [m]. `as_array()` is the (9,) vector in modes.STATE_FIELDS order that
    the actor, the critics and the store see."""

    theta: float
    v: float
    a: float
    omega: float
    d_o: float
    gamma_d: float
    rho: float
    alpha: float
    h: float

    @classmethod
    def of(cls, p: Perception, u_nominal: np.ndarray, rho: float, alpha: float) -> PolicyState:
        """s_t at perception p with the controller's desired input u_nominal [a, omega]; raises ValueError where
        a component is not finite."""
        s = build_state(p.x[2], p.x[3], u_nominal[0], u_nominal[1], p.d_o, p.grad, rho, alpha, p.h)
        return cls(*(float(value) for value in s))

    def as_array(self) -> np.ndarray:
        return np.array(astuple(self), dtype=np.float64)


class Controller(Protocol):
    name: str

    def reset(self) -> None: ...

    def nominal(self, p: Perception) -> np.ndarray: ...

    def act(self, p: Perception, u_nominal: np.ndarray, alpha: float | None) -> ControlStep: ...


@dataclass(frozen=True)
class EpisodeParams:
    """Everything one episode of `controller` needs, resolved from the config once (runtime.params):
    the sensed map's grid, the barrier, alpha's bounds, the reward's weights and forms (progress: reward.progress,
    psi_input: reward.psi_input), v_max [m/s] (the route speed's scale), gamma (the episode's discounted
    return), the robot's profile name, the planner, the simulated body, the simulator's rates, the LiDAR and the
    control rate [Hz], the realism the simulated robot runs under, and the movers of a world outside / inside the
    dynamic family (movers.count / movers.dynamic_count)."""

    controller: str
    map: MapParams
    barrier: Barrier
    alpha_bounds: AlphaBounds
    reward: RewardWeights
    progress: str
    psi_input: str
    v_max: float
    gamma: float
    robot: str
    planner: PlannerParams
    robot_profile: RobotProfile
    sim: SimParams
    lidar: LidarParams
    control_hz: float
    realism: Realism
    movers: MoverParams
    dynamic_movers: MoverParams
