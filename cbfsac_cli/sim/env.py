"""The episode protocol: one Jackal in one BARN world, stepped one control cycle at a time (BARN rules).

    sim = JackalSim(geometry, robot, lidar, sim_params, realism)   # headless; gui=True opens PyBullet's window
    obs = sim.reset(seed, movers, world_key)                 # start pose, goal 10 m ahead
    res = sim.step(np.array([a, omega]))                     # one 1/control_hz cycle of real physics

Status: SUCCESS within success_radius of the goal, COLLISION on any contact between the robot and an
obstacle, static or moving, whoever moved (wheels only touch the ground), TIMEOUT after timeout_s of simulated
time. A finished episode must be reset before it is stepped again.

Realism (`Realism`; IDEAL is the truth, no delay, the nominal robot):
- the robot reports a pose ESTIMATE (sim/odometry.py: wheel encoders and a gyro) in `StepResult.sensed`, and
  its scans are placed at the estimate; `StepResult.state` is the truth, for collisions, clearance and metrics;
- a command acts latency_s after it is given (a FIFO of physics steps between the decision and the wheels);
- the robot differs from its model: payload, floor friction and motor torque drawn per episode (ModelSpread);
- moving cylinders (geometry/movers.py) are kinematic bodies moved every physics step; the LiDAR sees them.

Determinism: reset() replaces the robot body and the movers (no cached contacts or motor state survive; the
static world is built once); the seed drives the LiDAR noise, and separate streams of it the model spread, the
odometry's errors and the movers' motion, so a seed and a command sequence give a bit-identical trajectory
(tests/integration/test_sim_episode.py), and IDEAL draws nothing beyond the LiDAR noise.

I/O edge: one PyBullet client per instance (many headless sims per process); plain dataclasses out.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from cbfsac_cli.control.latency import drive_command
from cbfsac_cli.geometry.clearance import FootprintClearance, rectangle_to_circles
from cbfsac_cli.geometry.movers import MoverField, MoverParams, mover_rng, plan_movers
from cbfsac_cli.geometry.world import WorldGeometry
from cbfsac_cli.modes import Outcome
from cbfsac_cli.sim._pybullet import p
from cbfsac_cli.sim.lidar import Lidar, LidarParams, Scan
from cbfsac_cli.sim.odometry import OdometryNoise, PoseEstimate, WheelOdometry
from cbfsac_cli.sim.robot import PLANE_LATERAL_FRICTION, RobotProfile, SkidSteerBody
from cbfsac_cli.sim.scene import add_ground, add_movers, add_obstacles, remove_bodies

#: Tags of the seed's independent random streams (numpy SeedSequence([seed, tag])): the LiDAR noise keeps the
#: bare seed, as before realism existed.
_SPREAD_STREAM, _ODOMETRY_STREAM = 0x5F12EAD, 0x0D0E7
#: Where a mover's body waits while it is out of the robot's reach (x, y) [m]: far off any arena.
_PARKED_XY: tuple[float, float] = (1.0e4, 1.0e4)
#: Gravity [m/s^2].
GRAVITY: float = 9.81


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


@dataclass(frozen=True)
class ModelSpread:
    """Ranges the robot is drawn from per episode, uniformly (domain randomisation; the controllers keep the
    nominal model): payload_kg [kg] added to the body's mass, friction [-] the floor's friction coefficient
    (the nominal floor is PLANE_LATERAL_FRICTION), torque_scale [-] the motors' torque limit relative to the
    profile's."""

    payload_kg: tuple[float, float]
    friction: tuple[float, float]
    torque_scale: tuple[float, float]


@dataclass(frozen=True)
class Realism:
    """How the simulated robot differs from the controllers' ideal: latency_s [s] from a command to the
    wheels; odometry: the pose estimate's errors (None: the estimate is the truth); spread: the per-episode
    model spread (None: the nominal robot)."""

    latency_s: float
    odometry: OdometryNoise | None
    spread: ModelSpread | None


#: The truth, no delay, the nominal robot (the paper's table: configs/ideal.toml); tests vary one part of it.
IDEAL = Realism(latency_s=0.0, odometry=None, spread=None)


def worst_braking(robot: RobotProfile, spread: ModelSpread | None, wheel_friction: float) -> float:
    """The least deceleration [m/s^2] the drawn robot can deliver: four motors at the lowest torque on the
    heaviest body, or the floor's grip at the lowest friction (wheel x floor coefficient, g), whichever binds."""
    mass, torque, floor = robot.mass, robot.wheel_torque_limit, PLANE_LATERAL_FRICTION
    if spread is not None:
        mass, torque, floor = mass + spread.payload_kg[1], torque * spread.torque_scale[0], spread.friction[0]
    return min(4.0 * torque / (robot.wheel_radius * mass), wheel_friction * floor * GRAVITY)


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
class Sensed:
    """What the robot knows after a cycle, and all that reaches its planner, controllers and policy: the pose
    estimate, the scan (placed at the estimate), the clock [s] and the goal (x, y) [m]."""

    estimate: PoseEstimate
    scan: Scan
    time: float
    goal: tuple[float, float]


@dataclass(frozen=True)
class StepResult:
    """What one cycle returns. state: the TRUE state (collisions, clearance, metrics only); sensed: what the
    robot knows (see Sensed); contact: the robot touched an obstacle during the cycle; clearance: true signed
    footprint-to-obstacle distance at the cycle's end, movers included [m]; time: simulated time [s]."""

    state: RobotState
    sensed: Sensed
    contact: bool
    clearance: float
    time: float
    status: Status
    goal: tuple[float, float]

    @property
    def scan(self) -> Scan:
        return self.sensed.scan


Observation = StepResult  # reset() returns the same record, at time 0 with status RUNNING


class JackalSim:
    """A PyBullet simulation of one robot in one world (see module doc)."""

    def __init__(self, geometry: WorldGeometry, robot: RobotProfile, lidar: LidarParams, sim: SimParams,
                 realism: Realism = IDEAL, gui: bool = False) -> None:
        ratio = sim.physics_hz / sim.control_hz
        if sim.physics_hz < 100.0 or abs(ratio - round(ratio)) > 1e-9:
            raise ValueError(f"physics_hz ({sim.physics_hz}) must be >= 100 and a multiple of control_hz")
        self.geometry = geometry
        self.robot = robot
        self.params = sim
        self.realism = realism
        self.lidar = Lidar(geometry, lidar)
        self._clearance = FootprintClearance(robot.length, robot.width, geometry)
        self.gui = gui
        self._substeps = int(round(ratio))
        self._client = p.connect(p.GUI if gui else p.DIRECT)
        self._body: SkidSteerBody | None = None
        self._plane = -1
        self._obstacles: list[int] = []
        self._rng = np.random.default_rng(0)
        self._steps = 0
        self._status = Status.RUNNING
        self._latency_steps = int(round(realism.latency_s * sim.physics_hz))
        self._pending: deque[tuple[float, float]] = deque()
        self._v_sent = 0.0
        odo = realism.odometry
        self._odometry_every = max(1, int(round(sim.physics_hz / odo.rate_hz))) if odo is not None else 0
        self._odometry: WheelOdometry | None = None
        self._estimate = PoseEstimate(0.0, 0.0, 0.0, 0.0, 0.0)
        self.movers = MoverField((), 0.0)
        self._mover_bodies: list[int] = []
        self._mover_reach = 0.0
        self._mover_xy: list[tuple[float, float]] = []  # where the movers are now [m]
        self._mover_placed: list[bool] = []  # whose body is at its mover's position (not parked off the arena)
        self._parking = not gui  # park the movers out of reach (_near_movers); the GUI shows them all
        self._cycle_xy = (0.0, 0.0)  # the robot's true position at the cycle's start [m]
        #: The episode's draws (model spread, odometry errors, movers), for the episode's record.
        self.draws: dict[str, float] = {}

    # ------------------------------------------------------------------ lifecycle
    def _build_world(self) -> None:
        """Physics settings, ground and obstacle mesh: once per instance (the mesh takes ~0.1 s)."""
        c = self._client
        p.resetSimulation(physicsClientId=c)
        p.setGravity(0.0, 0.0, -9.81, physicsClientId=c)
        # Cone friction off and many solver iterations: turning independent of the world heading (bench/model_gap.py).
        # numSubSteps stays 0: sub-stepping multiplies the motor torque limit.
        p.setPhysicsEngineParameter(fixedTimeStep=1.0 / self.params.physics_hz, numSubSteps=0,
                                    numSolverIterations=self.params.solver_iterations,
                                    enableConeFriction=0, deterministicOverlappingPairs=1, physicsClientId=c)
        if self.gui:
            p.configureDebugVisualizer(p.COV_ENABLE_RENDERING, 0, physicsClientId=c)
        self._plane = add_ground(c)
        self._obstacles = add_obstacles(c, self.geometry, visual=self.gui)
        if self.gui:
            p.configureDebugVisualizer(p.COV_ENABLE_RENDERING, 1, physicsClientId=c)

    def reset(self, seed: int, movers: MoverParams | None = None, world_key: str = "") -> Observation:
        """A fresh robot at the start pose at rest. `seed` drives the LiDAR noise and, through streams of its own,
        the model spread, the odometry's errors and (with `world_key`, the world's name) the movers' motion;
        movers: the moving cylinders' parameters (None or count 0: none)."""
        if self._body is None:
            self._build_world()
        else:  # a new body: no contact manifolds or motor state survive from the last episode
            p.removeBody(self._body.body, physicsClientId=self._client)
        self.draws = {}
        self._body = SkidSteerBody(self._client, self._drawn_robot(seed), self.geometry.start)
        self._place_movers(seed, movers, world_key)
        self._rng = np.random.default_rng(seed)
        odo = self.realism.odometry
        self._odometry = None
        if odo is not None:
            self._odometry = WheelOdometry(odo, self.robot.wheel_radius, self.geometry.start,
                                           np.random.default_rng([seed, _ODOMETRY_STREAM]))
            self.draws.update(odometry_radius_scale=self._odometry.radius_scale,
                              gyro_bias=self._odometry.gyro_bias)
        self._pending = deque([(0.0, 0.0)] * self._latency_steps)  # at rest until the first command arrives
        self._v_sent = 0.0  # the last speed command given [m/s]
        self._steps = 0
        self._status = Status.RUNNING
        return self._observe(contact=False)

    def _drawn_robot(self, seed: int) -> RobotProfile:
        """The episode's robot: the profile, or a draw of the model spread (payload, floor friction, torque)."""
        spread = self.realism.spread
        if spread is None:
            return self.robot
        rng = np.random.default_rng([seed, _SPREAD_STREAM])
        payload, friction, torque = (float(rng.uniform(*r)) for r in
                                     (spread.payload_kg, spread.friction, spread.torque_scale))
        p.changeDynamics(self._plane, -1, lateralFriction=friction, physicsClientId=self._client)
        self.draws.update(payload_kg=payload, floor_friction=friction, torque_scale=torque)
        return dataclasses.replace(self.robot, payload=payload,
                                   wheel_torque_limit=self.robot.wheel_torque_limit * torque)

    def _place_movers(self, seed: int, params: MoverParams | None, world_key: str) -> None:
        """This episode's movers, planned for the whole timeout, as kinematic bodies at their start."""
        empty = params is None or params.count == 0
        self._place_field(MoverField((), 0.0) if empty else
                          plan_movers(self.geometry, params, mover_rng(seed, world_key), self.params.timeout_s))

    def _place_field(self, field: MoverField) -> None:
        """Replace the movers with `field`'s, at their positions at time 0."""
        remove_bodies(self._client, self._mover_bodies)
        self.movers, self._mover_bodies = field, []
        self._mover_xy = [m.xy(0.0) for m in field.movers]
        self._mover_placed = [True] * len(field.movers)
        if not field.movers:
            return
        self._mover_bodies = add_movers(self._client, field.positions(0.0), field.radius,
                                        self.geometry.cylinder_height, visual=self.gui)
        # A mover farther than this from the robot's position at a cycle's start cannot touch the chassis during the
        # cycle: the half-diagonal, the radius, the robot's travel in a cycle at v_max, and 0.05 m of margin.
        self._mover_reach = (math.hypot(self.robot.length, self.robot.width) / 2 + field.radius
                             + self.robot.v_max / self.params.control_hz + 0.05)
        self.draws["movers"] = float(len(self._mover_bodies))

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
        """Apply u = [a [m/s^2], omega [rad/s]] (clipped to the profile's bounds) for one control cycle: the
        drive's speed command is v + a dt, and it reaches the wheels latency_s later. v is the estimated speed
        predicted to when the command arrives (the latency's compensation: see _speed_at_arrival).
        v_floor [m/s]: a lower speed limit than the profile's for this cycle (a manoeuvre backing up)."""
        if self._body is None:
            raise RuntimeError("call reset(seed) before step()")
        if self._status is not Status.RUNNING:
            raise RuntimeError(f"episode ended ({self._status.value}); call reset(seed)")
        prof = self.robot
        v_cmd, omega = drive_command(self._speed_at_arrival(), (u[0], u[1]), 1.0 / self.params.control_hz,
                                     prof.a_max, prof.omega_max, prof.v_min, prof.v_max, v_floor)
        self._v_sent = v_cmd
        contact = False
        dt = 1.0 / self.params.physics_hz
        odometry, every = self._odometry, self._odometry_every
        normals = odometry.draw(self._substeps // every) if odometry is not None else None
        pending = self._pending
        near = self._near_movers()
        for i in range(self._substeps):
            pending.append((v_cmd, omega))
            self._body.drive(*pending.popleft(), dt)
            if near:
                self._move_movers((self._steps + 1) * dt, near)
            p.stepSimulation(physicsClientId=self._client)
            self._steps += 1
            contact = contact or self._touching(near)
            if odometry is not None and (i + 1) % every == 0:
                assert normals is not None
                odometry.tick(*self._body.odometry_readings(), every * dt, normals[(i + 1) // every - 1])
        if self._mover_bodies:  # all of them at the last step's time (steps * dt, not self.time's steps / hz)
            self._mover_xy = [m.xy(self._steps * dt) for m in self.movers.movers]
        return self._observe(contact)

    def _speed_at_arrival(self) -> float:
        """The speed [m/s] a command given now builds on: the estimated speed, or with a latency, the estimate
        moved toward the speed command still in flight by what the drive can change in latency_s (a_max, the
        nominal model). Without it a braking command v + a dt arrives when v already is about v + a dt, and the
        robot brakes at half its budget (traced: a wall met head-on at 1.7 m/s; the wall tests of
        tests/integration/test_episode_runner.py)."""
        v = self._estimate.v
        if self._latency_steps == 0:
            return v
        reach = self.robot.a_max * self.realism.latency_s
        return v + min(max(self._v_sent - v, -reach), reach)

    def _near_movers(self) -> list[int]:
        """The movers that may come within _mover_reach of the robot during the cycle starting now (their reach
        plus their own travel in a cycle), placed every physics step; the others cannot touch the chassis this
        cycle, so their bodies wait off the arena (moving four bodies every step was ~0.2 ms of realism's 0.85 ms
        a cycle, docs/results.md) and only their positions at the cycle's end are computed, for the LiDAR and the
        clearance. All of them with the GUI open."""
        x, y = self._cycle_xy
        travel = 1.0 / self.params.control_hz
        near: list[int] = []
        for k, (mover, (mx, my)) in enumerate(zip(self.movers.movers, self._mover_xy, strict=True)):
            if not self._parking or math.hypot(mx - x, my - y) < self._mover_reach + mover.speed * travel:
                near.append(k)
            elif self._mover_placed[k]:
                p.resetBasePositionAndOrientation(self._mover_bodies[k], [_PARKED_XY[0] + 10.0 * k, _PARKED_XY[1],
                                                                          0.5 * self.geometry.cylinder_height],
                                                  [0.0, 0.0, 0.0, 1.0], physicsClientId=self._client)
                self._mover_placed[k] = False
        return near

    def _move_movers(self, t: float, near: list[int]) -> None:
        """Place the movers `near` (indices) where they are at time t [s] (kinematic: they push through whatever
        is there); the others keep their last positions in _mover_xy until the cycle's end."""
        c, z = self._client, 0.5 * self.geometry.cylinder_height
        movers, bodies, xy = self.movers.movers, self._mover_bodies, self._mover_xy
        for k in near:
            xy[k] = movers[k].xy(t)  # plain floats: called every physics step
            p.resetBasePositionAndOrientation(bodies[k], [*xy[k], z], [0.0, 0.0, 0.0, 1.0], physicsClientId=c)
            self._mover_placed[k] = True

    def _touching(self, near: list[int]) -> bool:
        """The chassis penetrates a static obstacle or one of the movers `near` (indices) within reach of it (of
        the robot's position at the cycle's start: _mover_reach covers a cycle's travel)."""
        body = self._body
        assert body is not None
        if any(body.touching(b) for b in self._obstacles):
            return True
        x, y = self._cycle_xy
        reach = self._mover_reach
        for k in near:
            mx, my = self._mover_xy[k]
            if math.hypot(mx - x, my - y) < reach and body.touching(self._mover_bodies[k]):
                return True
        return False

    def _observe(self, contact: bool) -> StepResult:
        assert self._body is not None
        state = RobotState(*self._body.state())
        self._cycle_xy = (state.x, state.y)
        movers = (np.array(self._mover_xy).reshape(-1, 2), self.movers.radius) if self._mover_bodies else None
        if self._odometry is None:
            estimate, frame = PoseEstimate(state.x, state.y, state.theta, state.v, state.omega), None
        else:
            estimate = self._odometry.estimate
            frame = estimate.pose
        self._estimate = estimate
        scan = self.lidar.scan(state.pose, self._rng, movers, frame)
        clearance = self._clearance(state.pose)
        if movers is not None:
            gaps = rectangle_to_circles(state.pose, self.robot.length, self.robot.width, *movers)
            clearance = min(clearance, float(gaps.min()))
        self._status = self._judge(state, contact)
        sensed = Sensed(estimate=estimate, scan=scan, time=self.time, goal=self.geometry.goal)
        return StepResult(state=state, sensed=sensed, contact=contact, clearance=clearance, time=self.time,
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
