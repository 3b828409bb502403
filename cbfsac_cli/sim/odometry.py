"""The pose estimate every controller acts on: dead reckoning from the simulated wheel encoders and a gyro.

BARN's Jackal drives on robot_localization's EKF odometry, which fuses the wheel encoders (forward speed) with
the IMU's gyro (yaw rate); no map or GPS correction. This module simulates that estimate: each odometry tick
(`OdometryNoise.rate_hz`, the Jackal's 50 Hz feedback) it reads the wheels' true angular speeds and the body's
true yaw rate from the simulator, corrupts them as the real sensors are corrupted, and integrates

    v = r (1 + e_r) (w_l + w_r) / 2,    omega = omega_true + b_g + n_g,
    theta += omega dt,  (x, y) += v dt (cos, sin)(theta at mid-step).

Error sources (configs/default.toml [odometry] gives the values and their sources):
- e_r: the wheel radius the odometry assumes, off by a per-episode draw N(0, wheel_radius_error^2) (tyre wear,
  pressure, payload): a distance scale error;
- n_w: white noise on each wheel's speed reading [rad/s] (encoder quantisation at 50 Hz);
- b_g: a per-episode gyro bias N(0, gyro_bias^2) [rad/s]: heading drift, the dominant long-run error;
- n_g: white gyro noise [rad/s per tick];
- slip: what the physics does to the wheels on the ground (skid-steer turns slip by design) is invisible to the
  encoders, as on the real robot.
Nothing here reads a true pose after the start: the start pose is known (the BARN protocol gives it).

I/O edge neighbour: no PyBullet here; the simulator (sim/env.py) feeds the readings and owns the random stream.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from cbfsac_cli.geometry.angles import wrap_angle_float


@dataclass(frozen=True)
class OdometryNoise:
    """rate_hz: odometry ticks per second [Hz] (a divisor of the physics rate is used: the nearest);
    wheel_radius_error: std of the per-episode relative wheel-radius error [-]; wheel_speed_noise: std of each
    wheel-speed reading [rad/s]; gyro_bias: std of the per-episode yaw-rate bias [rad/s]; gyro_noise: std of each
    yaw-rate reading [rad/s]."""

    rate_hz: float
    wheel_radius_error: float
    wheel_speed_noise: float
    gyro_bias: float
    gyro_noise: float


@dataclass(frozen=True)
class PoseEstimate:
    """The estimated state: x, y [m], theta [rad], v forward speed [m/s], omega yaw rate [rad/s]."""

    x: float
    y: float
    theta: float
    v: float
    omega: float

    @property
    def pose(self) -> tuple[float, float, float]:
        return (self.x, self.y, self.theta)


class WheelOdometry:
    """Dead reckoning from noisy wheel speeds and a biased gyro, started at a known pose at rest."""

    def __init__(self, noise: OdometryNoise, wheel_radius: float, start: tuple[float, float, float],
                 rng: np.random.Generator) -> None:
        self.noise = noise
        self._rng = rng
        self.radius_scale = 1.0 + float(rng.normal(0.0, noise.wheel_radius_error))
        self.gyro_bias = float(rng.normal(0.0, noise.gyro_bias))
        self._radius = wheel_radius * self.radius_scale
        self._x, self._y, self._theta = (float(c) for c in start)
        self._v = 0.0
        self._omega = 0.0

    def draw(self, ticks: int) -> list[list[float]]:
        """`ticks` rows of 3 standard normals for the next `ticks` readings (drawn in one call: per-tick draws
        cost more than the integration; plain floats: the tick's scalar arithmetic on numpy scalars cost more
        than the integration too)."""
        return self._rng.standard_normal((ticks, 3)).tolist()

    def tick(self, left: float, right: float, yaw_rate: float, dt: float, normals: Sequence[float]) -> None:
        """Integrate one tick of dt [s] from the true wheel speeds left / right [rad/s] and yaw rate [rad/s];
        `normals` (3,): this tick's standard normals (see draw)."""
        n = self.noise
        v = 0.5 * self._radius * (left + right + n.wheel_speed_noise * (normals[0] + normals[1]))
        omega = yaw_rate + self.gyro_bias + n.gyro_noise * normals[2]
        mid = self._theta + 0.5 * omega * dt
        self._x += v * dt * math.cos(mid)
        self._y += v * dt * math.sin(mid)
        self._theta = wrap_angle_float(self._theta + omega * dt)
        self._v, self._omega = v, omega

    @property
    def estimate(self) -> PoseEstimate:
        return PoseEstimate(self._x, self._y, self._theta, self._v, self._omega)
