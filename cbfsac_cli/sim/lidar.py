"""The simulated 2-D LiDAR: 270-degree scan from the true pose, cast exactly on the world's geometry and movers.

The beams are horizontal at mount_z, below the obstacles' height, so the planar cast of
geometry/raycast.py is exact for the PyBullet geometry too (tests/integration/test_sim_lidar.py checks it
against rayTestBatch to ~1 mm) at a fraction of the cost. Chassis pitch/roll is ignored (the beams stay
level); the robot does not occlude its own sensor (the rear 90 degrees are outside the field of view).

Ranges: exact distance plus optional N(0, noise_std^2) noise from the caller's Generator, clipped to
[range_min, range_max]; range_max means "no return".
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cbfsac_cli.geometry.raycast import WorldCaster, beam_angles
from cbfsac_cli.geometry.world import WorldGeometry


@dataclass(frozen=True)
class LidarParams:
    """fov_deg [deg], beams [-], range_min / range_max [m], noise_std [m], mount_x (ahead of the base
    centre) / mount_z (above ground) [m]."""

    fov_deg: float
    beams: int
    range_min: float
    range_max: float
    noise_std: float
    mount_x: float
    mount_z: float


@dataclass(frozen=True)
class Scan:
    """One scan. ranges (n,) [m] (range_max = no return); angles (n,) relative to the heading [rad];
    origin (2,) sensor position [m]; heading: robot yaw at the scan [rad]; range_max [m]."""

    ranges: np.ndarray
    angles: np.ndarray
    origin: np.ndarray
    heading: float
    range_max: float

    @property
    def world_angles(self) -> np.ndarray:
        """Beam angles in the world frame [rad]."""
        return self.angles + self.heading

    @property
    def hits(self) -> np.ndarray:
        """(n,) bool: beams that returned."""
        return self.ranges < self.range_max

    @property
    def hit_points(self) -> np.ndarray:
        """(k, 2) world end points of the beams that returned [m]."""
        hit = self.hits
        angles = self.world_angles[hit]
        return self.origin + self.ranges[hit, None] * np.column_stack([np.cos(angles), np.sin(angles)])


class Lidar:
    """A LiDAR over one WorldGeometry (ground truth: only the simulator holds it)."""

    def __init__(self, geometry: WorldGeometry, params: LidarParams) -> None:
        self.geometry = geometry
        self.params = params
        self.angles = beam_angles(params.fov_deg, params.beams)
        self._cast = WorldCaster(geometry)

    def scan(self, pose: tuple[float, float, float], rng: np.random.Generator | None = None,
             movers: tuple[np.ndarray, float] | None = None,
             frame: tuple[float, float, float] | None = None) -> Scan:
        """A scan from robot pose (x [m], y [m], theta [rad]); `rng` draws the range noise (if noise_std > 0).

        movers: (centres (K, 2) [m], radius [m]) of the moving cylinders, seen as the static ones are.
        frame: the pose the scan is reported at (origin, heading), the robot's estimate of `pose`: a real robot
        knows where its beams went only through its pose estimate, so drift bends the map. Default: `pose`."""
        prm = self.params
        theta = pose[2]
        origin = self._origin(pose)
        angles = self.angles + theta
        exact = self._cast(origin, angles, prm.range_max, movers)
        ranges = np.minimum(exact, prm.range_max)
        if prm.noise_std > 0.0:
            if rng is None:
                raise ValueError("noise_std > 0 needs a numpy Generator for the range noise")
            hit = ranges < prm.range_max
            ranges = np.where(hit, ranges + rng.normal(0.0, prm.noise_std, ranges.shape), ranges)
        ranges = np.clip(ranges, prm.range_min, prm.range_max)
        if frame is not None:
            origin, theta = self._origin(frame), frame[2]
        return Scan(ranges=ranges, angles=self.angles, origin=origin, heading=theta, range_max=prm.range_max)

    def _origin(self, pose: tuple[float, float, float]) -> np.ndarray:
        """The sensor's position [m] on a robot at pose."""
        x, y, theta = pose
        return np.array([x + self.params.mount_x * math.cos(theta), y + self.params.mount_x * math.sin(theta)])
