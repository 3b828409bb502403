"""The episode loop's own types (runtime.episode.loop): the paper's state s_t, built from a control.interface
Perception, and the parameters one episode is run with (EpisodeParams, resolved from the config by
runtime.params)."""

from __future__ import annotations

from dataclasses import astuple, dataclass
from typing import TYPE_CHECKING

import numpy as np

from cbfsac_cli.control.interface import Perception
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
