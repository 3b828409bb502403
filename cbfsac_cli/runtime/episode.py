"""One episode: the closed loop at the control rate, sim -> map/ESDF -> planner -> controller (-> ZCBF) -> sim.

Per cycle k (paper Fig. 2):
  1. perceive: fuse the LiDAR scan into the sensed map, ESDF kept current over the whole map, replan when due,
     d_o, grad d_o, h(x) and its Lie derivatives at the measured state;
  2. u_Lambda = the controller's desired input; s_k = [theta v a omega d_o gamma_d rho alpha h] with the alpha
     in force;
  3. the alpha source picks alpha for this cycle (SAC: alpha_dot, eq:alpha_update), the controller applies it;
  4. the simulator advances one cycle of real physics; the reward r_k is scored on what happened.
Only what the LiDAR has seen reaches steps 1-3; ground truth is used for collision, clearance and metrics.
"""

from __future__ import annotations

import math
import time
import zlib
from dataclasses import dataclass, field

import numpy as np

from cbfsac_cli.config import Config
from cbfsac_cli.geometry import barn
from cbfsac_cli.geometry.esdf import IncrementalEsdf
from cbfsac_cli.geometry.occupancy import OccupancyGrid
from cbfsac_cli.geometry.world import World, WorldGeometry
from cbfsac_cli.planning.costmap import SensedMap
from cbfsac_cli.planning.planner import GridView, Planner
from cbfsac_cli.planning.progress import progress, route_speed
from cbfsac_cli.rl.alpha_update import AlphaBounds
from cbfsac_cli.rl.reward import RewardWeights, compute_reward, discounted_return
from cbfsac_cli.rl.state import STATE_DIM, STATE_FIELDS, build_state
from cbfsac_cli.runtime import params
from cbfsac_cli.runtime.alpha_sources import AlphaDecision, AlphaSchedule
from cbfsac_cli.runtime.controllers import Controller, ControlStep, Perception
from cbfsac_cli.sim.env import JackalSim, Status, StepResult

_RHO, _ALPHA = STATE_FIELDS.index("rho"), STATE_FIELDS.index("alpha")

#: Trace channels kept per control cycle (units: s, m, m, rad, m/s, rad/s, -, m, m, m/s^2, rad/s, ...).
TRACE_FIELDS: tuple[str, ...] = (
    "t", "x", "y", "theta", "v", "omega", "alpha", "h", "d_o", "rho", "a_nom", "omega_nom", "a_cmd", "omega_cmd",
    "clearance", "intervened", "solve_ms",
)


@dataclass(frozen=True)
class EpisodeSpec:
    """What to run: a world, a controller, a ZCBF mode, the seed and the trial index (for the store)."""

    world: World
    controller: str  # mpc | pd | dwa
    cbf: str  # none | const | sac
    seed: int
    trial: int = 0
    alpha: float | None = None  # the constant alpha (cbf == "const")
    policy_version: int | None = None


@dataclass
class EpisodeResult:
    """meta: the episodes-table row; trace: per-cycle arrays (TRACE_FIELDS) and the final sensed map;
    transitions: zeta_k = (s, a, r, s_next, done, truncated) arrays when the alpha source learns."""

    meta: dict[str, object]
    trace: dict[str, np.ndarray]
    transitions: dict[str, np.ndarray] | None = None
    reward_terms: dict[str, float] = field(default_factory=dict)


class EpisodeRunner:
    """Holds the per-process pieces (config, simulator factory) and runs episodes one after another.

    The simulator of the last world is kept (headless only) and reused when the next episode is on the same
    world: building one costs ~70-110 ms (PyBullet client, ground, obstacle mesh), a tenth of a short episode;
    JackalSim.reset replaces the robot body, so the episode is bit-identical to one on a fresh simulator
    (tests/integration/test_sim_episode.py). `close()` releases it.
    """

    def __init__(self, cfg: Config, gui: bool = False) -> None:
        self.cfg = cfg
        self.gui = gui
        self.dt = cfg.rates.control_dt
        self._sim: tuple[tuple[object, ...], JackalSim] | None = None
        self.barrier = params.barrier(cfg)

    def close(self) -> None:
        """Close the kept simulator, if any (idempotent)."""
        if self._sim is not None:
            self._sim[1].close()
            self._sim = None

    def _release(self, sim: JackalSim, keep: bool) -> None:
        """After an episode: leave `sim` open if it is the kept one and `keep`, else close (and forget) it."""
        kept = self._sim is not None and self._sim[1] is sim
        if kept and keep:
            return
        if kept:
            self._sim = None
        sim.close()

    def _simulator(self, world: World, geometry: WorldGeometry, controller: str) -> JackalSim:
        """The kept simulator when `world` and the controller's limits and rate are the ones it was built for,
        else a new one (kept unless gui)."""
        cfg = self.cfg
        profile, rates = params.robot_profile(cfg, controller), params.sim_params(cfg, controller)
        key = (world.set_name, world.world_id, zlib.crc32(np.ascontiguousarray(world.grid).tobytes()), profile,
               rates)
        if self._sim is not None and self._sim[0] == key:
            return self._sim[1]
        self.close()
        sim = JackalSim(geometry, profile, params.lidar_params(cfg), rates, gui=self.gui)
        if not self.gui:
            self._sim = (key, sim)
        return sim

    # ------------------------------------------------------------------------------------------ perception
    @staticmethod
    def _outside(grid: OccupancyGrid, bounds: tuple[float, float, float, float]) -> np.ndarray:
        """Cells beyond the arena: the workspace the robot is told, closed to the planner (not sensed)."""
        nx, ny = grid.shape
        centres = grid.cell_centres(*np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij"))
        xmin, ymin, xmax, ymax = bounds
        return ((centres[..., 0] < xmin) | (centres[..., 0] > xmax) | (centres[..., 1] < ymin)
                | (centres[..., 1] > ymax))

    def _perceive(self, obs: StepResult, grid: OccupancyGrid, planner: Planner, t: float,
                  outside: np.ndarray, esdf: IncrementalEsdf) -> Perception:
        st = obs.state
        x = np.array([st.x, st.y, st.theta, st.v])
        scan = obs.scan
        grid.update(scan.origin, scan.world_angles, scan.ranges, scan.range_max)
        occupied = grid.occupied
        field = esdf.update(occupied)
        traj = planner.update(x, GridView(occupied | outside, grid.origin, grid.resolution), t)
        sample = field.sample(st.x, st.y)
        h, lf, lg = self.barrier.evaluate(x, field, sample)
        return Perception(x=x, field=field, d_o=sample.d, grad=sample.grad, h=h, lf=lf, lg=lg, traj=traj, t=t,
                          goal=np.asarray(obs.goal, dtype=float),
                          sensed=SensedMap(occupied, outside, grid.origin, grid.resolution))

    def _state(self, p: Perception, u_nom: np.ndarray, alpha: float | None, alpha_bounds_max: float) -> np.ndarray:
        rho = progress(p.traj, p.x[:2])
        alpha_in_state = alpha_bounds_max if alpha is None else alpha
        return build_state(p.x[2], p.x[3], u_nom[0], u_nom[1], p.d_o, p.grad, rho, alpha_in_state, p.h)

    # ------------------------------------------------------------------------------------------- episode
    def run(self, spec: EpisodeSpec, controller: Controller, alpha_source: AlphaSchedule) -> EpisodeResult:
        """Run one episode to success, collision or timeout."""
        cfg = self.cfg
        wall_start = time.perf_counter()
        geometry = barn.world_geometry(spec.world.grid)
        bounds = params.alpha_bounds(cfg, spec.controller)
        weights = params.reward_weights(cfg)
        rewards: list[float] = []  # every row's, for its discounted return (README "Reward and state")
        grid = OccupancyGrid(geometry.bounds, cfg.map.resolution, cfg.map.margin)
        outside = self._outside(grid, geometry.bounds)
        planner = Planner(params.planner_params(cfg, spec.controller), np.asarray(geometry.goal, dtype=float))
        esdf = IncrementalEsdf(grid.shape, grid.origin, grid.resolution, cfg.map.esdf_max_distance)
        controller.reset()
        alpha = alpha_source.reset()
        learns = alpha_source.learns
        trace: dict[str, list[float]] = {k: [] for k in TRACE_FIELDS}
        s_list: list[np.ndarray] = []
        a_list: list[float] = []
        act_list: list[float] = []
        r_list: list[float] = []
        steps: list[ControlStep] = []
        reward_sums: dict[str, float] = {}
        sim = self._simulator(spec.world, geometry, spec.controller)
        dt = 1.0 / params.control_hz(cfg, spec.controller)
        try:
            obs = sim.reset(spec.seed)
            p = self._perceive(obs, grid, planner, 0.0, outside, esdf)
            u_nom = controller.nominal(p)
            s = self._state(p, u_nom, alpha, bounds.alpha_max)
            path_length, min_clearance, last_xy = 0.0, obs.clearance, p.x[:2].copy()
            while True:
                decision = alpha_source.decide(s, dt) if alpha is not None or learns else None
                alpha_now = decision.alpha if decision is not None else None
                step = controller.act(p, u_nom, alpha_now)
                steps.append(step)
                obs = sim.step(step.u, step.v_floor)
                self._trace(trace, p, s, u_nom, step, alpha_now, obs)
                p = self._perceive(obs, grid, planner, obs.time, outside, esdf)
                path_length += float(np.linalg.norm(p.x[:2] - last_xy))
                last_xy = p.x[:2].copy()
                min_clearance = min(min_clearance, obs.clearance)
                u_nom = controller.nominal(p)
                s_next = self._state(p, u_nom, alpha_now if alpha_now is not None else alpha, bounds.alpha_max)
                collided = obs.status is Status.COLLISION
                reward, terms = self._reward(p, s_next, step, decision, bounds, dt, collided, weights)
                rewards.append(reward)
                for key, value in terms.items():
                    reward_sums[key] = reward_sums.get(key, 0.0) + value
                if learns and decision is not None:
                    s_list.append(s)
                    a_list.append(decision.alpha_dot)
                    act_list.append(decision.action)  # what the actor emitted: the learner trains on it
                    r_list.append(reward)
                s = s_next
                if obs.status is not Status.RUNNING:
                    break
            # The sensed map at the end (what the LiDAR had seen), flattened: the store keeps 1-D arrays.
            final_map = {"map_occupied": grid.occupied.astype(np.uint8).ravel(),
                         "map_known": grid.known.astype(np.uint8).ravel(),
                         "map_shape": np.array(grid.shape), "map_origin": grid.origin.copy(),
                         "map_resolution": np.array([grid.resolution])}
        except BaseException:
            self._release(sim, keep=False)  # an episode cut short leaves no simulator behind
            raise
        self._release(sim, keep=True)
        outcome = obs.status.value
        meta = self._meta(spec, outcome, obs.time, path_length, min_clearance, steps, planner,
                          time.perf_counter() - wall_start)
        gamma = cfg.sac.gamma
        meta["extra"].update({"return": discounted_return(rewards, gamma),  # type: ignore[union-attr]
                              "reward_terms": {k: round(v, 3) for k, v in reward_sums.items()}})
        diagnostics = getattr(controller, "diagnostics", None)
        if diagnostics is not None:  # the controller's own counts (the DWA's recoveries, escapes, ...)
            meta["extra"].update(diagnostics())  # type: ignore[union-attr]
        arrays = {k: np.asarray(v, dtype=np.float64) for k, v in trace.items()}
        arrays.update(final_map)
        transitions = None
        if learns and s_list:
            transitions = self._transitions(s_list, a_list, r_list, s, outcome)
            transitions["action"] = np.asarray(act_list, dtype=np.float64)
        return EpisodeResult(meta=meta, trace=arrays, transitions=transitions, reward_terms=reward_sums)

    def _reward(self, p: Perception, s_next: np.ndarray, step: ControlStep, decision: AlphaDecision | None,
                bounds: AlphaBounds, dt: float, collided: bool, weights: RewardWeights,
                ) -> tuple[float, dict[str, float]]:
        """r_k and its terms for the step into p, in the reward's configured forms (reward.progress,
        reward.psi_input). Rows without alpha: alpha_dot 0, alpha at its bound, psi from h alone."""
        r = self.cfg.reward
        rho = route_speed(p.traj, p.x, self.cfg.robot.v_max) if r.progress == "speed" else float(s_next[_RHO])
        c = step.cbf_constraint_wanted if r.psi_input == "wanted" else step.cbf_constraint
        alpha_dot = decision.alpha_dot if decision is not None else 0.0
        unclipped = float(decision.alpha_unclipped or 0.0) if decision is not None else float(s_next[_ALPHA])
        return compute_reward(d_o=p.d_o, rho=rho, alpha_dot=alpha_dot, alpha_unclipped=unclipped, bounds=bounds,
                              dt=dt, cbf_constraint=c if math.isfinite(c) else 0.0, h=p.h, collided=collided,
                              weights=weights)

    # ------------------------------------------------------------------------------------------- records
    @staticmethod
    def _trace(trace: dict[str, list[float]], p: Perception, s: np.ndarray, u_nom: np.ndarray, step: ControlStep,
               alpha: float | None, obs: StepResult) -> None:
        values = {
            "t": p.t, "x": p.x[0], "y": p.x[1], "theta": p.x[2], "v": p.x[3], "omega": obs.state.omega,
            "alpha": math.nan if alpha is None else alpha, "h": p.h, "d_o": p.d_o, "rho": float(s[6]),
            "a_nom": u_nom[0], "omega_nom": u_nom[1], "a_cmd": step.u[0], "omega_cmd": step.u[1],
            "clearance": obs.clearance, "intervened": float(step.intervened), "solve_ms": step.solve_ms,
        }
        for key, value in values.items():
            trace[key].append(float(value))

    @staticmethod
    def _transitions(s_list: list[np.ndarray], a_list: list[float], r_list: list[float], s_last: np.ndarray,
                     outcome: str) -> dict[str, np.ndarray]:
        s = np.asarray(s_list, dtype=np.float64).reshape(-1, STATE_DIM)
        s_next = np.vstack([s[1:], s_last[None, :]])
        n = s.shape[0]
        done = np.zeros(n, dtype=bool)
        truncated = np.zeros(n, dtype=bool)
        # d_t only for collision or goal; a timeout is a truncation, so the critic bootstraps through it.
        done[-1] = outcome in (Status.SUCCESS.value, Status.COLLISION.value)
        truncated[-1] = outcome == Status.TIMEOUT.value
        return {"s": s, "a": np.asarray(a_list, dtype=np.float64), "r": np.asarray(r_list, dtype=np.float64),
                "s_next": s_next, "done": done, "truncated": truncated}

    def _meta(self, spec: EpisodeSpec, outcome: str, sim_time: float, path_length: float, min_clearance: float,
              steps: list[ControlStep], planner: Planner, wall: float) -> dict[str, object]:
        world = spec.world
        ot = barn.optimal_time(barn.challenge_path_m(world.path))
        solve = np.array([s.solve_ms for s in steps if math.isfinite(s.solve_ms)])
        return {
            "world_set": world.set_name, "world_id": world.world_id, "controller": spec.controller,
            "cbf_mode": spec.cbf, "robot": self.cfg.robot.name, "seed": spec.seed, "trial": spec.trial,
            "policy_version": spec.policy_version, "outcome": outcome, "sim_time": sim_time,
            "path_length": path_length, "min_clearance": min_clearance,
            "barn_score": barn.barn_score(outcome == "success", sim_time, ot),
            "interventions": int(sum(s.intervened for s in steps)),
            "infeasible": int(sum(s.infeasible for s in steps)),
            "solve_ms_median": float(np.median(solve)) if solve.size else None,
            "solve_ms_p99": float(np.percentile(solve, 99)) if solve.size else None,
            "solve_ms_max": float(solve.max()) if solve.size else None,
            "wall_time": wall, "steps": len(steps),
            "extra": {"alpha": spec.alpha, "fallbacks": int(sum(s.fallback for s in steps)),
                      "replans": planner.replans, "planner_failures": planner.failures, "optimal_time": ot,
                      "planner_recoveries": planner.recoveries},
        }
