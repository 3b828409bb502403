"""What an episode leaves behind: the per-cycle trace, the transition tuples zeta_k for the replay buffer, and the
episodes-table row. Plain accumulators; the loop (runtime.episode.loop) calls them once per cycle."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from cbfsac_cli.control.interface import ControlStep, Perception
from cbfsac_cli.geometry import barn
from cbfsac_cli.geometry.occupancy import OccupancyGrid
from cbfsac_cli.geometry.world import World
from cbfsac_cli.modes import STATE_DIM, TERMINAL_OUTCOMES, TRACE_FIELDS, Outcome
from cbfsac_cli.planning.planner import Planner
from cbfsac_cli.runtime.episode.alpha_sources import AlphaDecision
from cbfsac_cli.runtime.episode.cycle import PolicyState
from cbfsac_cli.sim.env import RobotState, StepResult


class Trace:
    """The per-cycle channels of modes.TRACE_FIELDS, one value each per control cycle."""

    def __init__(self) -> None:
        self.channels: dict[str, list[float]] = {k: [] for k in TRACE_FIELDS}

    def add(self, p: Perception, estimate: np.ndarray, s: PolicyState, u_nominal: np.ndarray, step: ControlStep,
            alpha: float | None, result: StepResult, truth: RobotState) -> None:
        """One cycle: where the robot truly was (truth: x, y, theta, v at the cycle's start) and thought it was
        (estimate: the pose estimate, the *_est channels; p.x is it at the command's arrival), what was perceived
        (p, s), wanted (u_nominal) and sent (step),
        and what the simulator measured after it (result: the turn rate reached, the true clearance)."""
        values = {
            "t": p.t, "x": truth.x, "y": truth.y, "theta": truth.theta, "v": truth.v, "omega": result.state.omega,
            "x_est": estimate[0], "y_est": estimate[1], "theta_est": estimate[2], "v_est": estimate[3],
            "alpha": math.nan if alpha is None else alpha, "h": p.h, "d_o": p.d_o, "rho": s.rho,
            "a_nom": u_nominal[0], "omega_nom": u_nominal[1], "a_cmd": step.u[0], "omega_cmd": step.u[1],
            "clearance": result.clearance, "intervened": float(step.intervened), "solve_ms": step.solve_ms,
        }
        for key, value in values.items():
            self.channels[key].append(float(value))

    def pose_error(self) -> float:
        """The largest distance between the estimated and the true position over the episode [m] (0 if empty)."""
        c = self.channels
        if not c["x"]:
            return 0.0
        return float(np.hypot(np.subtract(c["x_est"], c["x"]), np.subtract(c["y_est"], c["y"])).max())

    def arrays(self, grid: OccupancyGrid) -> dict[str, np.ndarray]:
        """The channels as float64 arrays, with the sensed map at the end (what the LiDAR had seen), flattened:
        the store keeps 1-D arrays."""
        arrays = {k: np.asarray(v, dtype=np.float64) for k, v in self.channels.items()}
        arrays.update({"map_occupied": grid.occupied.astype(np.uint8).ravel(),
                       "map_known": grid.known.astype(np.uint8).ravel(),
                       "map_shape": np.array(grid.shape), "map_origin": grid.origin.copy(),
                       "map_resolution": np.array([grid.resolution])})
        return arrays


@dataclass
class Transitions:
    """zeta_k = (s_k, a_k, r_k, s_k+1, d_k, truncated_k) of the cycles a learning alpha source decided, and the
    unit action the actor emitted (the learner trains on it)."""

    s: list[np.ndarray] = field(default_factory=list)
    alpha_dot: list[float] = field(default_factory=list)
    action: list[float] = field(default_factory=list)
    r: list[float] = field(default_factory=list)

    def add(self, s: PolicyState, decision: AlphaDecision, reward: float) -> None:
        self.s.append(s.as_array())
        self.alpha_dot.append(decision.alpha_dot)
        self.action.append(decision.action)
        self.r.append(reward)

    def arrays(self, s_last: PolicyState, outcome: str) -> dict[str, np.ndarray] | None:
        """The tuples as arrays (None where none was recorded); s_k+1 of the last is s_last. d_k only for collision
        or goal; a timeout is a truncation, so the critic bootstraps through it."""
        if not self.s:
            return None
        s = np.asarray(self.s, dtype=np.float64).reshape(-1, STATE_DIM)
        n = s.shape[0]
        done = np.zeros(n, dtype=bool)
        truncated = np.zeros(n, dtype=bool)
        done[-1] = outcome in TERMINAL_OUTCOMES
        truncated[-1] = outcome == Outcome.timeout
        return {"s": s, "a": np.asarray(self.alpha_dot, dtype=np.float64), "r": np.asarray(self.r, dtype=np.float64),
                "s_next": np.vstack([s[1:], s_last.as_array()[None, :]]), "done": done, "truncated": truncated,
                "action": np.asarray(self.action, dtype=np.float64)}


@dataclass
class Odometry:
    """Path length [m] and the least true clearance [m] so far."""

    last_xy: np.ndarray
    min_clearance: float
    path_length: float = 0.0

    def add(self, xy: np.ndarray, clearance: float) -> None:
        self.path_length += float(np.linalg.norm(xy - self.last_xy))
        self.last_xy = xy.copy()
        self.min_clearance = min(self.min_clearance, clearance)


def episode_row(world: World, identity: dict[str, object], alpha: float | None, outcome: str, sim_time: float,
                odometry: Odometry, steps: list[ControlStep], planner: Planner, wall: float) -> dict[str, object]:
    """The episodes-table row: `identity` (controller, cbf_mode, robot, seed, trial, policy_version), the outcome
    and its figures, the constant alpha (None for other modes), the controller's counts and timings, and the
    planner's."""
    ot = barn.optimal_time(barn.challenge_path_m(world.path))
    solve = np.array([s.solve_ms for s in steps if math.isfinite(s.solve_ms)])
    return {
        "world_set": world.set_name, "world_id": world.world_id, **identity, "outcome": outcome,
        "sim_time": sim_time, "path_length": odometry.path_length, "min_clearance": odometry.min_clearance,
        "barn_score": barn.barn_score(outcome == Outcome.success, sim_time, ot),
        "interventions": int(sum(s.intervened for s in steps)),
        "infeasible": int(sum(s.infeasible for s in steps)),
        "solve_ms_median": float(np.median(solve)) if solve.size else None,
        "solve_ms_p99": float(np.percentile(solve, 99)) if solve.size else None,
        "solve_ms_max": float(solve.max()) if solve.size else None,
        "wall_time": wall, "steps": len(steps),
        "extra": {"alpha": alpha, "fallbacks": int(sum(s.fallback for s in steps)), "replans": planner.replans,
                  "planner_failures": planner.failures, "optimal_time": ot, "planner_recoveries": planner.recoveries},
    }
