"""The simulated skid-steer robot (Clearpath Jackal by default): URDF from a RobotProfile, wheel motors, state.

Platform choice: every dimension and limit comes from `RobotProfile`; the URDF is generated from the
profile (assets/*.urdf.template), so a second platform is a profile, not a file. The paper's Spot runs as
configs/robots/spot.toml sets it: the Jackal's body with Spot's lower speed / turn-rate limits (the sim clips
u to the profile's bounds and ramps omega at its rate), which keeps BARN passable for both.

Drive (measured for this robot, bench/model_gap.py): u = [a, omega] (eq:unicycle_dynamics) becomes
v_cmd = v + a dt each control cycle (v the measured forward speed), and (v_cmd, omega) are ramped per physics
step (a_max, omega_accel_max) and mapped to wheel speeds with the effective track
(track x effective_track_factor); the wheels are velocity motors with a torque limit. The base is never moved
by resetBaseVelocity nor by integrating the unicycle: the gap between the two is what the paper studies.

I/O edge: PyBullet lives here; every call passes physicsClientId; no PyBullet id leaves sim/.
"""

from __future__ import annotations

import math
import os
import tempfile
from dataclasses import dataclass
from importlib import resources
from string import Template

from cbfsac_cli.sim._pybullet import p

#: Each wheel's share of the total mass [-] (a Jackal wheel is ~0.5 kg of 17 kg).
WHEEL_MASS_FRACTION: float = 0.03
#: Friction that makes skid-steer turning heading-independent (measured, bench/model_gap.py): plane mu set explicitly
#: (createMultiBody's default is 0.5 and the two multiply), wheel mu 0.8, sideways grip cut to 30 %.
PLANE_LATERAL_FRICTION: float = 1.0
WHEEL_LATERAL_FRICTION: float = 0.8
WHEEL_ANISOTROPIC_FRICTION: tuple[float, float, float] = (1.0, 0.3, 1.0)
#: Spawn height above the resting height [m]: avoids initial ground penetration.
SPAWN_LIFT: float = 0.002

#: Collision groups: wheels touch only the ground, so the chassis box (the footprint) is the only part
#: that can hit an obstacle (sphere wheels are wider than the real 4 cm wheels).
GROUND_GROUP, CHASSIS_GROUP, WHEEL_GROUP, OBSTACLE_GROUP = 1, 2, 4, 8

_WHEELS: tuple[tuple[str, float, float], ...] = (  # name, x sign, y sign (left = +y)
    ("front_left", 1.0, 1.0), ("front_right", 1.0, -1.0), ("rear_left", -1.0, 1.0), ("rear_right", -1.0, -1.0),
)


@dataclass(frozen=True)
class RobotProfile:
    """A skid-steer platform: dimensions [m, kg] and motion limits (SI units).

    length, width, height: chassis box = footprint x height above ground; ground_clearance: chassis underside
    height; track: lateral, wheelbase: longitudinal wheel separation; v_min/v_max [m/s], a_max [m/s^2],
    omega_max [rad/s]: bounds of u and v; wheel_torque_limit [N m] per motor; effective_track_factor [-]:
    skid-steer slip (effective / geometric track); omega_accel_max [rad/s^2]: ramp of the omega command;
    payload [kg]: carried on the chassis, at its centre, beyond `mass` (the model spread's draw; 0 nominal).
    """

    name: str
    length: float
    width: float
    height: float
    ground_clearance: float
    mass: float
    wheel_radius: float
    track: float
    wheelbase: float
    v_min: float
    v_max: float
    a_max: float
    omega_max: float
    wheel_torque_limit: float
    effective_track_factor: float
    omega_accel_max: float
    payload: float = 0.0


def _box_inertia(mass: float, a: float, b: float) -> float:
    """Moment of inertia of a box about an axis across the two other sides a, b [kg m^2]."""
    return mass * (a * a + b * b) / 12.0


def urdf_text(profile: RobotProfile) -> str:
    """The robot's URDF, filled from the profile (see assets/skid_steer.urdf.template)."""
    assets = resources.files("cbfsac_cli.sim") / "assets"
    body = Template((assets / "skid_steer.urdf.template").read_text())
    wheel = Template((assets / "wheel.urdf.template").read_text())
    wheel_mass = WHEEL_MASS_FRACTION * profile.mass
    chassis_mass = profile.mass - 4.0 * wheel_mass + profile.payload
    chassis_h = profile.height - profile.ground_clearance
    wheel_i = 0.4 * wheel_mass * profile.wheel_radius**2  # solid sphere, matching the collision shape
    wheels = "".join(
        wheel.substitute(wheel=name, wheel_mass=f"{wheel_mass:.6g}", wheel_i=f"{wheel_i:.6g}",
                         wheel_radius=f"{profile.wheel_radius:.6g}", x=f"{sx * profile.wheelbase / 2:.6g}",
                         y=f"{sy * profile.track / 2:.6g}")
        for name, sx, sy in _WHEELS
    )
    return body.substitute(
        name=profile.name, length=f"{profile.length:.6g}", width=f"{profile.width:.6g}",
        chassis_h=f"{chassis_h:.6g}", chassis_mass=f"{chassis_mass:.6g}",
        chassis_z=f"{profile.ground_clearance + chassis_h / 2 - profile.wheel_radius:.6g}",
        chassis_ixx=f"{_box_inertia(chassis_mass, profile.width, chassis_h):.6g}",
        chassis_iyy=f"{_box_inertia(chassis_mass, profile.length, chassis_h):.6g}",
        chassis_izz=f"{_box_inertia(chassis_mass, profile.length, profile.width):.6g}",
        wheels=wheels,
    )


def wheel_speeds(v: float, omega: float, profile: RobotProfile) -> tuple[float, float]:
    """Left and right wheel angular speeds [rad/s] for body speed v [m/s] and turn rate omega [rad/s]."""
    half_track = 0.5 * profile.track * profile.effective_track_factor
    return (v - omega * half_track) / profile.wheel_radius, (v + omega * half_track) / profile.wheel_radius


def _ramp(current: float, target: float, max_step: float) -> float:
    """`current` moved toward `target` by at most `max_step`."""
    return current + min(max(target - current, -max_step), max_step)  # plain floats: called every physics step


class SkidSteerBody:
    """The robot body in one PyBullet client: loading, wheel commands, true state."""

    def __init__(self, client: int, profile: RobotProfile, pose: tuple[float, float, float]) -> None:
        self._client = client
        self.profile = profile
        fd, path = tempfile.mkstemp(suffix=".urdf", prefix=f"cbfsac_{profile.name}_")
        try:
            with os.fdopen(fd, "w") as fh:
                fh.write(urdf_text(profile))
            orientation = p.getQuaternionFromEuler([0.0, 0.0, pose[2]], physicsClientId=client)
            self.body = p.loadURDF(path, basePosition=[pose[0], pose[1], profile.wheel_radius + SPAWN_LIFT],
                                   baseOrientation=orientation, physicsClientId=client)
        finally:
            os.unlink(path)
        self._joints = [self._joint_index(f"{name}_wheel_joint") for name, _, _ in _WHEELS]
        self._left = [sy > 0 for _, _, sy in _WHEELS]
        self._last_speeds: tuple[float, float] | None = None
        self._configure()
        self.v_drive = 0.0  # ramped body-speed command [m/s]
        self.omega_drive = 0.0  # ramped turn-rate command [rad/s]

    def _joint_index(self, name: str) -> int:
        for j in range(p.getNumJoints(self.body, physicsClientId=self._client)):
            if p.getJointInfo(self.body, j, physicsClientId=self._client)[1].decode() == name:
                return j
        raise RuntimeError(f"URDF has no joint {name!r}")

    def _configure(self) -> None:
        c = self._client
        p.changeDynamics(self.body, -1, linearDamping=0.0, angularDamping=0.0, physicsClientId=c)
        p.setCollisionFilterGroupMask(self.body, -1, CHASSIS_GROUP, GROUND_GROUP | OBSTACLE_GROUP,
                                      physicsClientId=c)
        for j in self._joints:
            p.changeDynamics(self.body, j, lateralFriction=WHEEL_LATERAL_FRICTION, spinningFriction=0.0,
                             rollingFriction=0.0, anisotropicFriction=list(WHEEL_ANISOTROPIC_FRICTION),
                             linearDamping=0.0, angularDamping=0.0, jointDamping=0.0, physicsClientId=c)
            p.setCollisionFilterGroupMask(self.body, j, WHEEL_GROUP, GROUND_GROUP, physicsClientId=c)
        self._apply_wheel_speeds(0.0, 0.0)

    def _apply_wheel_speeds(self, left: float, right: float) -> None:
        if (left, right) == self._last_speeds:  # unchanged: skip the call (~40 us)
            return
        self._last_speeds = (left, right)
        targets = [left if is_left else right for is_left in self._left]
        # forces= is mandatory: PyBullet's default motor force is huge (wheelspin, wheelies).
        p.setJointMotorControlArray(self.body, self._joints, p.VELOCITY_CONTROL, targetVelocities=targets,
                                    forces=[self.profile.wheel_torque_limit] * 4, physicsClientId=self._client)

    def drive(self, v_cmd: float, omega_cmd: float, dt: float) -> None:
        """Ramp the drive toward (v_cmd [m/s], omega_cmd [rad/s]) over one physics step dt [s], set motors."""
        prof = self.profile
        self.v_drive = _ramp(self.v_drive, v_cmd, prof.a_max * dt)
        self.omega_drive = _ramp(self.omega_drive, omega_cmd, prof.omega_accel_max * dt)
        self._apply_wheel_speeds(*wheel_speeds(self.v_drive, self.omega_drive, prof))

    def state(self) -> tuple[float, float, float, float, float]:
        """True (x [m], y [m], theta [rad], v [m/s] forward, omega [rad/s]) of the base."""
        c = self._client
        pos, quat = p.getBasePositionAndOrientation(self.body, physicsClientId=c)
        lin, ang = p.getBaseVelocity(self.body, physicsClientId=c)
        theta = p.getEulerFromQuaternion(quat, physicsClientId=c)[2]
        v = lin[0] * math.cos(theta) + lin[1] * math.sin(theta)
        return float(pos[0]), float(pos[1]), float(theta), float(v), float(ang[2])

    def odometry_readings(self) -> tuple[float, float, float]:
        """What the wheel encoders and the gyro read, before their errors: the mean true angular speed of the left
        and of the right wheels [rad/s], and the base's true yaw rate [rad/s]."""
        c = self._client
        states = p.getJointStates(self.body, self._joints, physicsClientId=c)
        left = right = 0.0
        for state, is_left in zip(states, self._left, strict=True):
            if is_left:
                left += state[1]
            else:
                right += state[1]
        yaw_rate = p.getBaseVelocity(self.body, physicsClientId=c)[1][2]
        return 0.5 * left, 0.5 * right, float(yaw_rate)

    def touching(self, other: int) -> bool:
        """True when the robot penetrates body `other` (contact points with distance <= 0)."""
        points = p.getContactPoints(bodyA=self.body, bodyB=other, physicsClientId=self._client)
        return any(pt[8] <= 0.0 for pt in points)
