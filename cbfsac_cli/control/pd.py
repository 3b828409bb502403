"""PD trajectory-tracking controller Lambda for the second-order unicycle (paper section VI-B).

Errors of the robot position p against the reference point r(t), in the reference's frame
(t_r = [cos theta_r, sin theta_r], n_r = [-sin theta_r, cos theta_r]):
    s_e = (p - r) . t_r   along-track [m],   y_e = (p - r) . n_r   cross-track [m],   theta_e = theta - theta_r.
Commands, with the reference feed-forward a_r (signed tangential acceleration) and omega_r:
    a     = a_r - k_s s_e - k_v (v - v_r)
    omega = omega_r - k_y v y_e - k_theta theta_e
Linearised, s_e'' + k_v s_e' + k_s s_e = 0 and y_e'' + k_theta y_e' + k_y v^2 y_e = 0: the cross-track loop
stiffens with speed, so the gains are chosen for well-damped poles at cruise speed (see PDGains).

Pure: numpy only. Output u_Lambda = [a, omega], clipped to the input bounds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cbfsac_cli.control.mpc_reference import TrajectoryLike
from cbfsac_cli.control.unicycle import InputBounds, clip_input, wrap_angle

#: Below this reference speed [m/s] the tangential acceleration is taken as 0.
_V_EPS = 1e-6


@dataclass(frozen=True)
class PDGains:
    """PD tracking gains.

    k_s: along-track position gain [1/s^2]. k_v: speed gain [1/s].
    k_y: cross-track gain [1/m^2] (omega term k_y v y_e). k_theta: heading gain [1/s].
    """

    k_s: float
    k_v: float
    k_y: float
    k_theta: float


@dataclass(frozen=True)
class ReferencePoint:
    """r at one time: position (2,) [m], theta [rad], v [m/s], a (tangential) [m/s^2], omega [rad/s]."""

    position: np.ndarray
    theta: float
    v: float
    a: float
    omega: float


def reference_point(traj: TrajectoryLike, t: float) -> ReferencePoint:
    """Sample the trajectory at t into a ReferencePoint (a = r'' . r' / ||r'||, the signed ||r''||)."""
    vel = np.asarray(traj.velocity(t), dtype=float)
    acc = np.asarray(traj.acceleration(t), dtype=float)
    speed = math.hypot(vel[0], vel[1])
    a_r = float(vel @ acc) / speed if speed > _V_EPS else 0.0
    return ReferencePoint(
        position=np.asarray(traj.position(t), dtype=float),
        theta=float(traj.theta_r(t)),
        v=speed,
        a=a_r,
        omega=float(traj.omega_r(t)),
    )


def tracking_errors(x: np.ndarray, ref: ReferencePoint) -> tuple[float, float, float]:
    """(s_e [m], y_e [m], theta_e [rad]) of state x = [x, y, theta, v] against ref; theta_e wrapped."""
    cos_r, sin_r = math.cos(ref.theta), math.sin(ref.theta)
    ex, ey = float(x[0] - ref.position[0]), float(x[1] - ref.position[1])
    s_e = ex * cos_r + ey * sin_r
    y_e = -ex * sin_r + ey * cos_r
    theta_e = float(wrap_angle(float(x[2]) - ref.theta))
    return s_e, y_e, theta_e


def pd_control(x: np.ndarray, ref: ReferencePoint, gains: PDGains, bounds: InputBounds) -> np.ndarray:
    """u_Lambda = [a, omega] (2,) [m/s^2, rad/s] tracking ref from state x, clipped to the input box."""
    s_e, y_e, theta_e = tracking_errors(x, ref)
    v = float(x[3])
    a = ref.a - gains.k_s * s_e - gains.k_v * (v - ref.v)
    omega = ref.omega - gains.k_y * v * y_e - gains.k_theta * theta_e
    return clip_input(np.array([a, omega]), bounds)
