"""Progress along the current trajectory (paper section V-C).

t* = argmin_{t in [t0, tf]} ||r(t) - (x_t^0, y_t^0)||,   rho = t* / T_r   (t* counted from t0, so rho in [0, 1]).

Pure: numpy.
"""

from __future__ import annotations

import math

import numpy as np

from cbfsac_cli.planning.trajectory import Trajectory

#: Coarse search step along the trajectory [s]; refined afterwards by a local projection.
_COARSE_DT = 0.02


def t_star(traj: Trajectory, xy: np.ndarray) -> float:
    """Absolute time t* in [t0, tf] [s] of the trajectory point closest to xy (2,) [m].

    A dense scan finds the closest sample; two Newton-like projections onto the local tangent refine it.
    """
    times, points = traj.sample(_COARSE_DT)
    xy = np.asarray(xy, dtype=float)
    k = int(np.argmin(np.einsum("ij,ij->i", points - xy, points - xy)))
    t = float(times[k])
    lo, hi = float(times[max(k - 1, 0)]), float(times[min(k + 1, times.size - 1)])
    for _ in range(2):
        vel, acc = traj.velocity(t), traj.acceleration(t)
        err = traj.position(t) - xy
        # d/dt ||r - xy||^2 / 2 = err . v ; second derivative v . v + err . a
        curvature = float(vel @ vel + err @ acc)
        if curvature <= 1e-12:
            break
        t = min(max(t - float(err @ vel) / curvature, lo), hi)
    best = float(times[k])
    if np.linalg.norm(traj.position(t) - xy) < np.linalg.norm(points[k] - xy):
        best = t
    return best


def progress(traj: Trajectory, xy: np.ndarray) -> float:
    """rho = (t* - t0) / T_r in [0, 1] [-]; 0 for a zero-length trajectory."""
    if traj.duration <= 0.0:
        return 0.0
    return (t_star(traj, xy) - traj.t0) / traj.duration


def route_speed(traj: Trajectory, x: np.ndarray, v_max: float) -> float:
    """Speed along the route, v cos(theta - theta_r(t*)) / v_max in [-1, 1] [-] (reward.progress = "speed").

    x: state [x, y, theta, v]; v_max [m/s]. Positive while the robot drives along the reference's direction at
    its nearest point, 0 at rest or across it, negative backwards: the progress the paper's rho term means to
    reward, read every cycle (t*/T_r hardly moves on a trajectory replanned every few seconds).
    """
    heading = traj.theta_r(t_star(traj, np.asarray(x[:2], dtype=float)))
    rate = float(x[3]) * math.cos(float(x[2]) - heading) / v_max
    return min(1.0, max(-1.0, rate))
