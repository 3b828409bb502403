"""One episode: the closed loop at the control rate, sim -> map/ESDF -> planner -> controller (-> ZCBF) -> sim.

Per cycle k (paper Fig. 2), in the order `EpisodeRunner.run` reads:
  1. perceive: fuse the LiDAR scan into the sensed map, keep the ESDF current over the whole map;
  2. plan: replan the reference r(t; t0) when due; d_o, grad d_o, h(x) and its Lie derivatives at the measured
     state, u_Lambda = the controller's desired input, s_k = [theta v a omega d_o gamma_d rho alpha h] with the
     alpha in force (an `Observation`);
  3. decide alpha: the alpha source picks alpha for this cycle (SAC: alpha_dot, eq:alpha_update);
  4. control: the controller applies it (the ZCBF filter or the MPC's barrier rows);
  5. step: the simulator advances one cycle of real physics;
  6. record: perceive and plan again at the new state (steps 1-2 of cycle k+1), score the reward r_k on what
     happened, keep the trace and the transition zeta_k.
Only what the LiDAR has seen and the pose estimate (sim.env.Sensed) reach steps 1-4; ground truth (the true
pose, the movers) is used for collision, clearance and metrics: `perceive` takes a Sensed, never a StepResult.
`EpisodeLoop` holds one episode's pieces and offers the stages one by one (the Gymnasium environment,
cbfsac_cli.gym, drives the same stages with an external action).
"""

from __future__ import annotations

import math
import time
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from cbfsac_cli.control.interface import Controller, ControlStep, Perception, ScanPoints, SensedMap
from cbfsac_cli.control.latency import CommandsInFlight, drive_command
from cbfsac_cli.geometry import barn
from cbfsac_cli.geometry.esdf import IncrementalEsdf
from cbfsac_cli.geometry.occupancy import OccupancyGrid
from cbfsac_cli.geometry.world import World, WorldGeometry
from cbfsac_cli.modes import ControllerName
from cbfsac_cli.planning.planner import GridView, Planner
from cbfsac_cli.planning.progress import progress, route_speed
from cbfsac_cli.rl.reward import compute_reward, discounted_return
from cbfsac_cli.runtime.episode.alpha_sources import AlphaDecision, AlphaSource
from cbfsac_cli.runtime.episode.cycle import EpisodeParams, PolicyState
from cbfsac_cli.runtime.episode.records import Odometry, Trace, Transitions, episode_row
from cbfsac_cli.sim.env import JackalSim, RobotState, Sensed, Status, StepResult


@dataclass(frozen=True)
class EpisodeSpec:
    """What to run: a world, a controller, a ZCBF mode, the seed and the trial index (for the store)."""

    world: World
    controller: str  # modes.ControllerName
    cbf: str  # modes.CbfMode
    seed: int
    trial: int = 0
    alpha: float | None = None  # the constant alpha (cbf == "const")
    policy_version: int | None = None


@dataclass
class EpisodeResult:
    """meta: the episodes-table row; trace: per-cycle arrays (modes.TRACE_FIELDS) and the final sensed map;
    transitions: zeta_k = (s, a, r, s_next, done, truncated) arrays when the alpha source learns."""

    meta: dict[str, object]
    trace: dict[str, np.ndarray]
    transitions: dict[str, np.ndarray] | None = None
    reward_terms: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class Observation:
    """What the loop knows at the start of a cycle: the perception p, u_Lambda (u_nominal, [a, omega]) and s_t."""

    p: Perception
    u_nominal: np.ndarray
    state: PolicyState


@dataclass(frozen=True)
class CycleResult:
    """One cycle's end: the simulator's answer, the next observation, r_k and its terms, and how the episode
    stands (running, or its outcome)."""

    result: StepResult
    observation: Observation
    reward: float
    terms: dict[str, float]
    status: Status


class EpisodeRunner:
    """Holds the per-process pieces (the episode parameters, the simulator) and runs episodes one after another.

    The simulator of the last world is kept (headless only) and reused when the next episode is on the same
    world: building one costs ~70-110 ms (PyBullet client, ground, obstacle mesh), a tenth of a short episode;
    JackalSim.reset replaces the robot body, so the episode is bit-identical to one on a fresh simulator
    (tests/integration/test_sim_episode.py). `close()` releases it.
    """

    def __init__(self, episode_params: Callable[[str], EpisodeParams], gui: bool = False) -> None:
        """episode_params: a controller's name -> its EpisodeParams (runtime.params.episode_params on a config)."""
        self._resolve = episode_params
        self.gui = gui
        self._sim: tuple[tuple[object, ...], JackalSim] | None = None
        self._params: dict[str, EpisodeParams] = {}

    def params(self, controller: str) -> EpisodeParams:
        """The episode parameters of `controller` (resolved once per runner)."""
        if controller not in self._params:
            self._params[controller] = self._resolve(controller)
        return self._params[controller]

    def close(self) -> None:
        """Close the kept simulator, if any (idempotent)."""
        if self._sim is not None:
            self._sim[1].close()
            self._sim = None

    def release(self, sim: JackalSim, keep: bool) -> None:
        """After an episode: leave `sim` open if it is the kept one and `keep`, else close (and forget) it."""
        kept = self._sim is not None and self._sim[1] is sim
        if kept and keep:
            return
        if kept:
            self._sim = None
        sim.close()

    def simulator(self, world: World, geometry: WorldGeometry, ep: EpisodeParams) -> JackalSim:
        """The kept simulator when `world` and the controller's limits and rate are the ones it was built for,
        else a new one (kept unless gui)."""
        key = (world.set_name, world.world_id, zlib.crc32(np.ascontiguousarray(world.grid).tobytes()),
               ep.robot_profile, ep.sim, ep.realism)
        if self._sim is not None and self._sim[0] == key:
            return self._sim[1]
        self.close()
        sim = JackalSim(geometry, ep.robot_profile, ep.lidar, ep.sim, ep.realism, gui=self.gui)
        if not self.gui:
            self._sim = (key, sim)
        return sim

    def run(self, spec: EpisodeSpec, controller: Controller, alpha_source: AlphaSource) -> EpisodeResult:
        """Run one episode to success, collision or timeout."""
        loop = EpisodeLoop(self, spec, controller, alpha_source)
        try:
            now = loop.begin()  # perceive + plan at t = 0
            while loop.running:
                decision = loop.decide_alpha(now)
                step = loop.control(now, decision)
                result = loop.step(step)
                now = loop.record(now, decision, step, result).observation  # perceive + plan, reward, trace
            return loop.finish()
        except BaseException:
            loop.abort()
            raise


class EpisodeLoop:
    """One episode's pieces (sensed map, ESDF, planner, simulator, controller, alpha source) and its records,
    with the stages of a cycle as methods: begin, then decide_alpha -> control -> step -> record while running,
    then finish (or abort)."""

    def __init__(self, runner: EpisodeRunner, spec: EpisodeSpec, controller: Controller,
                 alpha_source: AlphaSource) -> None:
        self.runner, self.spec, self.controller, self.alpha_source = runner, spec, controller, alpha_source
        self.ep = ep = runner.params(spec.controller)
        self.wall_start = time.perf_counter()
        self.geometry = barn.world_geometry(spec.world.grid)
        self.grid = OccupancyGrid(self.geometry.bounds, ep.map.resolution, ep.map.margin)
        self.outside = _outside(self.grid, self.geometry.bounds)
        self.planner = Planner(ep.planner, np.asarray(self.geometry.goal, dtype=float))
        self.esdf = IncrementalEsdf(self.grid.shape, self.grid.origin, self.grid.resolution,
                                    ep.map.esdf_max_distance)
        controller.reset()
        self.alpha0 = alpha_source.reset()  # alpha(0); None: no ZCBF
        self.dt = 1.0 / ep.control_hz
        self.trace, self.transitions = Trace(), Transitions()
        self.steps: list[ControlStep] = []
        self.rewards: list[float] = []  # every row's, for its discounted return (docs/reward-and-state.md)
        self.reward_sums: dict[str, float] = {}
        self.sim = runner.simulator(spec.world, self.geometry, ep)
        self.last: StepResult | None = None
        self.final: Observation | None = None  # the latest observation (s_k+1 of the last transition)
        self.truth: RobotState | None = None  # the true state at the latest observation (trace and metrics only)
        self.odometry: Odometry | None = None
        # the latency's compensation: the controllers act on the state at the command's arrival (control/latency.py)
        self.in_flight = CommandsInFlight(ep.realism.latency_s, self.dt, ep.robot_profile.a_max)
        self.estimate = np.zeros(4)  # the latest pose estimate [x, y, theta, v] (the trace's *_est channels)
        self.acting = np.zeros(4)  # the state the latest perception was evaluated at: the estimate at arrival
        self.time_now = 0.0  # [s] of the latest perception

    @property
    def running(self) -> bool:
        return self.last is None or self.last.status is Status.RUNNING

    # --------------------------------------------------------------------------------------- the stages
    def begin(self) -> Observation:
        """Reset the simulator with the episode's seed; the first observation."""
        world = self.spec.world
        movers = self.ep.dynamic_movers if world.family == "dynamic" else self.ep.movers
        self.last = result = self.sim.reset(self.spec.seed, movers, world.key)
        self.final = now = self.observe(result.sensed, 0.0, self.alpha0)
        self.truth = result.state
        self.odometry = Odometry(last_xy=np.array([result.state.x, result.state.y]), min_clearance=result.clearance)
        return now

    def decide_alpha(self, now: Observation) -> AlphaDecision | None:
        """This cycle's alpha from the episode's source (None: no ZCBF and nothing to learn)."""
        if self.alpha0 is None and not self.alpha_source.learns:
            return None
        return self.alpha_source.decide(now.state, self.dt)

    def control(self, now: Observation, decision: AlphaDecision | None) -> ControlStep:
        """The controller's input under this cycle's alpha (the ZCBF filter or barrier rows where it is given)."""
        step = self.controller.act(now.p, now.u_nominal, decision.alpha if decision is not None else None)
        self.steps.append(step)
        return step

    def step(self, step: ControlStep) -> StepResult:
        """One control period of physics."""
        self.send(step)
        self.last = self.sim.step(step.u, step.v_floor)
        return self.last

    def send(self, step: ControlStep) -> None:
        """Put step's command in flight: the drive's speed command builds on the speed at arrival, as the
        simulated drive's does (sim/env.py JackalSim._speed_at_arrival)."""
        prof = self.ep.robot_profile
        v_cmd, omega = drive_command(float(self.acting[3]), step.u, self.dt, prof.a_max, prof.omega_max,
                                     prof.v_min, prof.v_max, step.v_floor)
        self.in_flight.send(self.time_now, v_cmd, omega)

    def record(self, now: Observation, decision: AlphaDecision | None, step: ControlStep,
               result: StepResult) -> CycleResult:
        """Perceive and plan at the new state, score r_k, keep the trace and the transition zeta_k."""
        alpha_now = decision.alpha if decision is not None else None
        assert self.odometry is not None and self.truth is not None
        self.trace.add(now.p, self.estimate, now.state, now.u_nominal, step, alpha_now, result, self.truth)
        nxt = self.observe(result.sensed, result.time, alpha_now if alpha_now is not None else self.alpha0)
        self.truth = result.state
        self.odometry.add(np.array([result.state.x, result.state.y]), result.clearance)
        reward, terms = self.reward(now, nxt, step, decision, result.status)
        self.rewards.append(reward)
        for key, value in terms.items():
            self.reward_sums[key] = self.reward_sums.get(key, 0.0) + value
        if self.alpha_source.learns and decision is not None:
            self.transitions.add(now.state, decision, reward)
        self.final = nxt
        return CycleResult(result=result, observation=nxt, reward=reward, terms=terms, status=result.status)

    def finish(self) -> EpisodeResult:
        """The episode's row, trace and transitions; the simulator is kept for the next episode on this world."""
        self.runner.release(self.sim, keep=True)
        assert self.last is not None and self.odometry is not None and self.final is not None
        spec, outcome = self.spec, self.last.status.value
        identity = {"controller": spec.controller, "cbf_mode": spec.cbf, "robot": self.ep.robot, "seed": spec.seed,
                    "trial": spec.trial, "policy_version": spec.policy_version}
        meta = episode_row(spec.world, identity, spec.alpha, outcome, self.last.time, self.odometry, self.steps,
                           self.planner, time.perf_counter() - self.wall_start)
        extra: dict[str, object] = meta["extra"]  # type: ignore[assignment]
        extra.update({"return": discounted_return(self.rewards, self.ep.gamma),
                      "reward_terms": {k: round(v, 3) for k, v in self.reward_sums.items()}})
        extra.update({k: round(v, 6) for k, v in self.sim.draws.items()})  # the model spread's and movers' draws
        extra["pose_error"] = round(self.trace.pose_error(), 4)
        diagnostics = getattr(self.controller, "diagnostics", None)
        if diagnostics is not None:  # the controller's own counts (the DWA's recoveries, escapes, ...)
            extra.update(diagnostics())
        transitions = self.transitions.arrays(self.final.state, outcome) if self.alpha_source.learns else None
        return EpisodeResult(meta=meta, trace=self.trace.arrays(self.grid), transitions=transitions,
                             reward_terms=self.reward_sums)

    def abort(self) -> None:
        """An episode cut short leaves no simulator behind."""
        self.runner.release(self.sim, keep=False)

    # ------------------------------------------------------------------------------------ perceive, plan
    def observe(self, sensed: Sensed, t: float, alpha: float | None) -> Observation:
        """Perceive and plan at what the robot senses: the Observation s_t is built from (alpha: the one in
        force; None, no ZCBF, puts alpha_max in the state)."""
        p = self.perceive(sensed, t)
        u_nominal = self.controller.nominal(p)
        rho = progress(p.traj, p.x[:2])
        state = PolicyState.of(p, u_nominal, rho, self.ep.alpha_bounds.alpha_max if alpha is None else alpha)
        return Observation(p=p, u_nominal=u_nominal, state=state)

    def perceive(self, sensed: Sensed, t: float) -> Perception:
        """Fuse the scan into the sensed map and the ESDF (the scan is placed at the pose estimate), replan when
        due, and evaluate the barrier at x, the estimate moved on by the commands in flight to when a command
        chosen now reaches the wheels (the estimate itself without latency)."""
        st = sensed.estimate
        self.estimate = np.array([st.x, st.y, st.theta, st.v])
        self.time_now = t
        self.acting = x = self.in_flight.arrival(self.estimate, t)
        scan = sensed.scan
        self.grid.update(scan.origin, scan.world_angles, scan.ranges, scan.range_max)
        occupied = self.grid.occupied
        distance = self.esdf.update(occupied)
        grid = self.grid
        traj = self.planner.update(x, GridView(occupied | self.outside, grid.origin, grid.resolution), t)
        sample = distance.sample(float(x[0]), float(x[1]))
        h, lf, lg = self.ep.barrier.evaluate(x, distance, sample)
        # the DWA's obstacle layer takes the returns (laser_geometry drops the beams with no return)
        returns = ScanPoints(scan.origin, scan.hit_points) if self.controller.name == ControllerName.dwa.value else None
        return Perception(x=x, field=distance, d_o=sample.d, grad=sample.grad, h=h, lf=lf, lg=lg, traj=traj, t=t,
                          goal=np.asarray(sensed.goal, dtype=float),
                          sensed=SensedMap(occupied, self.outside, grid.origin, grid.resolution, returns))

    # -------------------------------------------------------------------------------------------- reward
    def reward(self, now: Observation, nxt: Observation, step: ControlStep, decision: AlphaDecision | None,
               status: Status) -> tuple[float, dict[str, float]]:
        """r_k and its terms for the step from now into nxt ending in `status`, in the reward's configured forms
        (reward.progress, reward.psi_input, reward.d_o_form). Rows without alpha: alpha_dot 0, alpha at its bound,
        psi from h alone."""
        ep, p, s = self.ep, nxt.p, nxt.state
        rho = route_speed(p.traj, p.x, ep.v_max) if ep.progress == "speed" else s.rho
        c = step.cbf_constraint_wanted if ep.psi_input == "wanted" else step.cbf_constraint
        alpha_dot = decision.alpha_dot if decision is not None else 0.0
        unclipped = float(decision.alpha_unclipped or 0.0) if decision is not None else s.alpha
        return compute_reward(d_o=p.d_o, rho=rho, alpha_dot=alpha_dot, alpha_unclipped=unclipped,
                              bounds=ep.alpha_bounds, dt=self.dt, cbf_constraint=c if math.isfinite(c) else 0.0,
                              h=p.h, collided=status is Status.COLLISION, weights=ep.reward, d_o_before=now.p.d_o,
                              arrived=status is Status.SUCCESS, manoeuvre=step.manoeuvre)


def _outside(grid: OccupancyGrid, bounds: tuple[float, float, float, float]) -> np.ndarray:
    """Cells beyond the arena: the workspace the robot is told, closed to the planner (not sensed)."""
    nx, ny = grid.shape
    centres = grid.cell_centres(*np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij"))
    xmin, ymin, xmax, ymax = bounds
    return ((centres[..., 0] < xmin) | (centres[..., 0] > xmax) | (centres[..., 1] < ymin)
            | (centres[..., 1] > ymax))
