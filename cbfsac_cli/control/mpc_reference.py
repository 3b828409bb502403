"""The MPC's reference r(k dt), k = 0..N, as plain arrays (paper VI-A), and a sampler for trajectory objects.

The MPC depends on these arrays only, not on the planner's Trajectory class. Pure: numpy only.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

# Below this reference speed [m/s] the tangential acceleration uses |r''| with the sign of the last motion.
_V_EPS = 1e-6


@dataclass(frozen=True)
class Reference:
    """Reference states and inputs sampled at t0 + k dt, k = 0..N.

    position: (N+1, 2) r(k dt) [m].
    theta: (N+1,) theta_r = atan2(y_r', x_r') [rad], continuous (unwrapped) along the horizon.
    v: (N+1,) ||r'|| [m/s].
    a: (N+1,) reference acceleration [m/s^2]: the SIGNED tangential acceleration r'' . r' / ||r'||, i.e. the
       paper's ||r''|| with the sign of dv/dt (||r''|| alone could never brake and would include the
       centripetal part, which the unicycle's a cannot produce).
    omega: (N+1,) omega_r, reference angular velocity [rad/s].
    Inputs use indices 0..N-1; index N only keeps the arrays the same length.
    """

    position: np.ndarray
    theta: np.ndarray
    v: np.ndarray
    a: np.ndarray
    omega: np.ndarray

    @property
    def horizon(self) -> int:
        """N, the number of prediction steps the reference covers."""
        return int(self.position.shape[0]) - 1

    def states(self) -> np.ndarray:
        """(N+1, 4) reference states [x_r, y_r, theta_r, v_r]."""
        return np.column_stack([self.position, self.theta, self.v])

    def inputs(self) -> np.ndarray:
        """(N, 2) reference inputs u_r = [a_r, omega_r]."""
        return np.column_stack([self.a[:-1], self.omega[:-1]])


class TrajectoryLike(Protocol):
    """What the sampler needs from a planned trajectory r(t) (time t [s] in the trajectory's clock)."""

    def position(self, t: float) -> np.ndarray: ...

    def velocity(self, t: float) -> np.ndarray: ...

    def acceleration(self, t: float) -> np.ndarray: ...

    def theta_r(self, t: float) -> float: ...

    def omega_r(self, t: float) -> float: ...


def tangential_acceleration(velocity: np.ndarray, acceleration: np.ndarray) -> np.ndarray:
    """Signed tangential acceleration r'' . r' / ||r'|| [m/s^2] for (n, 2) arrays; 0 where the speed is ~0."""
    speed = np.linalg.norm(velocity, axis=1)
    dot = np.einsum("ij,ij->i", velocity, acceleration)
    return np.where(speed > _V_EPS, dot / np.maximum(speed, _V_EPS), 0.0)


def sample_reference(trajectory: TrajectoryLike, t0: float, dt: float, horizon: int) -> Reference:
    """Sample `trajectory` at t0 + k dt, k = 0..horizon, into a Reference (t0, dt in seconds)."""
    times = t0 + dt * np.arange(horizon + 1)
    batch = getattr(trajectory, "kinematics", None)  # the planner's Trajectory: one vectorised evaluation
    if batch is not None:
        position, velocity, acceleration, theta, omega = batch(times)
        return Reference(position=position, theta=np.unwrap(theta), v=np.linalg.norm(velocity, axis=1),
                         a=tangential_acceleration(velocity, acceleration), omega=omega)
    position = np.array([np.asarray(trajectory.position(t), dtype=float) for t in times])
    velocity = np.array([np.asarray(trajectory.velocity(t), dtype=float) for t in times])
    acceleration = np.array([np.asarray(trajectory.acceleration(t), dtype=float) for t in times])
    theta = np.unwrap(np.array([float(trajectory.theta_r(t)) for t in times]))
    omega = np.array([float(trajectory.omega_r(t)) for t in times])
    return Reference(
        position=position,
        theta=theta,
        v=np.linalg.norm(velocity, axis=1),
        a=tangential_acceleration(velocity, acceleration),
        omega=omega,
    )
