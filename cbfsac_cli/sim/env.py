"""The episode protocol: one Jackal in one BARN world, stepped one control cycle at a time (BARN rules).

    sim = JackalSim(geometry, robot, lidar, sim_params)      # headless; gui=True opens PyBullet's window
    obs = sim.reset(seed)                                    # start pose, goal 10 m ahead
    res = sim.step(np.array([a, omega]))                     # one 1/control_hz cycle of real physics

Status: SUCCESS within success_radius of the goal, COLLISION on any contact between the robot and an
obstacle (wheels only touch the ground), TIMEOUT after timeout_s of simulated time. A finished episode
must be reset before it is stepped again.

Determinism: reset() replaces the robot body (no cached contacts or motor state survive; the static world
is built once), and the seed only drives the LiDAR noise, so a seed and a command sequence give a
bit-identical trajectory (tests/integration/test_sim_episode.py).

I/O edge: one PyBullet client per instance (many headless sims per process); plain dataclasses out.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

from cbfsac_cli.geometry.clearance import FootprintClearance
from cbfsac_cli.geometry.world import WorldGeometry
from cbfsac_cli.modes import Outcome
from cbfsac_cli.sim._pybullet import p
from cbfsac_cli.sim.lidar import Lidar, LidarParams, Scan
from cbfsac_cli.sim.robot import RobotProfile, SkidSteerBody
from cbfsac_cli.sim.scene import add_ground, add_obstacles


@dataclass(frozen=True)
class SimParams:
    """control_hz: control cycle rate [Hz]; physics_hz: PyBullet step rate [Hz] (>= 100, a multiple of
    control_hz); solver_iterations: PyBullet constraint-solver iterations per step [-]; timeout_s: episode
    limit [s of simulated time]; success_radius: goal tolerance [m]."""

    control_hz: float
    physics_hz: float
    solver_iterations: int
    timeout_s: float
    success_radius: float


class Status(enum.StrEnum):
    """Where an episode stands after a step: still running, or ended with one of the outcomes (modes.Outcome)."""

    RUNNING = "running"
    SUCCESS = Outcome.success.value
    COLLISION = Outcome.collision.value
    TIMEOUT = Outcome.timeout.value


@dataclass(frozen=True)
class RobotState:
    """True state: x, y [m], theta [rad], v forward speed [m/s], omega turn rate [rad/s]."""

    x: float
    y: float
    theta: float
    v: float
    omega: float

    @property
    def pose(self) -> tuple[float, float, float]:
        return (self.x, self.y, self.theta)


@dataclass(frozen=True)
class StepResult:
    """What one cycle returns. contact: the robot touched an obstacle during the cycle; clearance: true
    signed footprint-to-obstacle distance at the cycle's end [m]; time: simulated time [s]."""

    state: RobotState
    scan: Scan
    contact: bool
    clearance: float
    time: float
    status: Status
    goal: tuple[float, float]


Observation = StepResult  # reset() returns the same record, at time 0 with status RUNNING


class JackalSim:
    """A PyBullet simulation of one robot in one world (see module doc)."""

    def __init__(self, geometry: WorldGeometry, robot: RobotProfile, lidar: LidarParams, sim: SimParams,
                 gui: bool = False) -> None:
        ratio = sim.physics_hz / sim.control_hz
        if sim.physics_hz < 100.0 or abs(ratio - round(ratio)) > 1e-9:
            raise ValueError(f"physics_hz ({sim.physics_hz}) must be >= 100 and a multiple of control_hz")
        self.geometry = geometry
        self.robot = robot
        self.params = sim
        self.lidar = Lidar(geometry, lidar)
        self._clearance = FootprintClearance(robot.length, robot.width, geometry)
        self.gui = gui
        self._substeps = int(round(ratio))
        self._client = p.connect(p.GUI if gui else p.DIRECT)
        self._body: SkidSteerBody | None = None
        self._obstacles: list[int] = []
        self._rng = np.random.default_rng(0)
        self._steps = 0
        self._status = Status.RUNNING

    # ------------------------------------------------------------------ lifecycle
    def _build_world(self) -> None:
        """Physics settings, ground and obstacle mesh: once per instance (the mesh takes ~0.1 s)."""
        c = self._client
        p.resetSimulation(physicsClientId=c)
        p.setGravity(0.0, 0.0, -9.81, physicsClientId=c)
        # Cone friction off and many solver iterations: turning independent of the world heading (DESIGN.md).
        # numSubSteps stays 0: sub-stepping multiplies the motor torque limit.
        p.setPhysicsEngineParameter(fixedTimeStep=1.0 / self.params.physics_hz, numSubSteps=0,
                                    numSolverIterations=self.params.solver_iterations,
                                    enableConeFriction=0, deterministicOverlappingPairs=1, physicsClientId=c)
        if self.gui:
            p.configureDebugVisualizer(p.COV_ENABLE_RENDERING, 0, physicsClientId=c)
        add_ground(c)
        self._obstacles = add_obstacles(c, self.geometry, visual=self.gui)
        if self.gui:
            p.configureDebugVisualizer(p.COV_ENABLE_RENDERING, 1, physicsClientId=c)

    def reset(self, seed: int) -> Observation:
        """A fresh robot at the start pose at rest; `seed` drives the LiDAR noise."""
        if self._body is None:
            self._build_world()
        else:  # a new body: no contact manifolds or motor state survive from the last episode
            p.removeBody(self._body.body, physicsClientId=self._client)
        self._body = SkidSteerBody(self._client, self.robot, self.geometry.start)
        self._rng = np.random.default_rng(seed)
        self._steps = 0
        self._status = Status.RUNNING
        return self._observe(contact=False)

    def close(self) -> None:
        """Disconnect the PyBullet client (idempotent)."""
        if self._client >= 0:
            p.disconnect(physicsClientId=self._client)
            self._client = -1

    def __enter__(self) -> JackalSim:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ stepping
    @property
    def time(self) -> float:
        """Simulated time since reset [s]."""
        return self._steps / self.params.physics_hz

    def step(self, u: np.ndarray, v_floor: float | None = None) -> StepResult:
        """Apply u = [a [m/s^2], omega [rad/s]] (clipped to the profile's bounds) for one control cycle.
        v_floor [m/s]: a lower speed limit than the profile's for this cycle (a manoeuvre backing up)."""
        if self._body is None:
            raise RuntimeError("call reset(seed) before step()")
        if self._status is not Status.RUNNING:
            raise RuntimeError(f"episode ended ({self._status.value}); call reset(seed)")
        prof = self.robot
        a = float(np.clip(u[0], -prof.a_max, prof.a_max))
        omega = float(np.clip(u[1], -prof.omega_max, prof.omega_max))
        dt_control = 1.0 / self.params.control_hz
        v_min = prof.v_min if v_floor is None else min(prof.v_min, v_floor)
        v_cmd = float(np.clip(self._body.state()[3] + a * dt_control, v_min, prof.v_max))
        contact = False
        dt = 1.0 / self.params.physics_hz
        for _ in range(self._substeps):
            self._body.drive(v_cmd, omega, dt)
            p.stepSimulation(physicsClientId=self._client)
            self._steps += 1
            contact = contact or any(self._body.touching(b) for b in self._obstacles)
        return self._observe(contact)

    def _observe(self, contact: bool) -> StepResult:
        assert self._body is not None
        state = RobotState(*self._body.state())
        scan = self.lidar.scan(state.pose, self._rng)
        clearance = self._clearance(state.pose)
        self._status = self._judge(state, contact)
        return StepResult(state=state, scan=scan, contact=contact, clearance=clearance, time=self.time,
                          status=self._status, goal=self.geometry.goal)

    def _judge(self, state: RobotState, contact: bool) -> Status:
        if contact:
            return Status.COLLISION
        gx, gy = self.geometry.goal
        if math.hypot(state.x - gx, state.y - gy) <= self.params.success_radius:
            return Status.SUCCESS
        if self.time >= self.params.timeout_s - 1e-9:
            return Status.TIMEOUT
        return Status.RUNNING
