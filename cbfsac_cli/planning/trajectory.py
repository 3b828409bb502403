"""A time-parameterised C2 trajectory r(t; t0) in the plane, and its reference quantities.

r is a cubic spline in time through finely sampled points, so position, velocity and acceleration are
continuous (C2). theta_r = atan2(y_r', x_r') and omega_r = (x' y'' - y' x'') / ||r'||^2 (the signed curvature
times the speed). Outside [t0, tf] the reference rests at its end points (velocity and acceleration 0).

Scalar queries (position(t), velocity(t), ... : the controllers ask ~10-100 per cycle) evaluate the spline's
pieces in plain Python floats with the operations of scipy's PPoly evaluation (interval search, then
sum of c_k s^k accumulated from the constant term up), so they return the same bits as calling the
CubicSpline at ~1/20 of its per-call cost; tests/unit/test_planner.py checks the two agree exactly.

Pure: numpy, scipy.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

#: Below this speed [m/s] the heading comes from the path's geometric tangent, and omega_r is 0.
_V_EPS = 1e-2


def _piece_value(coeffs: list[float], step: float) -> float:
    """sum_k coeffs[-1-k] step^k in scipy PPoly's order: 0 + constant term first, powers by repeated products."""
    last = len(coeffs) - 1
    res, z = 0.0 + coeffs[last], 1.0
    for k in range(last - 1, -1, -1):
        z = z * step
        res = res + coeffs[k] * z
    return res


class Trajectory:
    """r(t; t0) through `positions` (n, 2) [m] at times t0 + `times` (n,) [s] (times[0] = 0, increasing).

    v_start, v_end: (2,) velocities imposed at the ends [m/s] (clamped spline), or None for natural ends.
    headings: (n,) geometric tangent heading at each sample [rad], used where the speed is ~0.
    fallback: True when the planner could not find a path and this is a stand-in (straight line / old plan).
    """

    def __init__(
        self,
        t0: float,
        times: np.ndarray,
        positions: np.ndarray,
        headings: np.ndarray,
        v_start: np.ndarray | None = None,
        v_end: np.ndarray | None = None,
        fallback: bool = False,
    ) -> None:
        self.t0 = float(t0)
        self.times = np.asarray(times, dtype=float)
        self.positions = np.asarray(positions, dtype=float)
        self.headings = np.asarray(headings, dtype=float)
        self.fallback = fallback
        self._duration = float(self.times[-1])  # a plain float: read on every scalar query
        self._ends = (v_start, v_end)
        if v_start is None or v_end is None:
            bc: str | tuple = "natural"
        else:
            bc = ((1, np.asarray(v_start, dtype=float)), (1, np.asarray(v_end, dtype=float)))
        self._spline = CubicSpline(self.times, self.positions, axis=0, bc_type=bc)
        self._d1 = self._spline.derivative(1)
        self._d2 = self._spline.derivative(2)
        self._pieces: list[list[list[list[float]]]] | None = None  # built on the first scalar query

    def _eval(self, order: int, tau: float) -> tuple[float, float]:
        """r, r' or r'' (order 0, 1, 2) at local time tau in [0, T_r] [s], exactly as the scipy spline gives it.

        Mirrors scipy.interpolate PPoly evaluation: interval i with x_i <= tau < x_i+1 (the last one closed),
        s = tau - x_i, then res = 0 + c_K + c_K-1 s + c_K-2 s^2 + ..., powers built by repeated products.
        """
        if self._pieces is None:
            self._breaks = self._spline.x.tolist()
            # per spline, per interval, per axis: the coefficients, highest power first
            self._pieces = [np.ascontiguousarray(pp.c).transpose(1, 2, 0).tolist()
                            for pp in (self._spline, self._d1, self._d2)]
        breaks = self._breaks
        i = min(max(bisect.bisect_right(breaks, tau) - 1, 0), len(breaks) - 2)
        step = tau - breaks[i]
        cx, cy = self._pieces[order][i]
        return _piece_value(cx, step), _piece_value(cy, step)

    @property
    def duration(self) -> float:
        """T_r = tf - t0 [s]."""
        return self._duration

    @property
    def t_final(self) -> float:
        """tf [s]."""
        return self.t0 + self.duration

    def _local(self, t: float) -> tuple[float, bool]:
        """(time since t0 clamped to [0, T_r], whether t lies inside [t0, tf])."""
        tau = t - self.t0
        inside = 0.0 <= tau <= self._duration
        return min(max(tau, 0.0), self._duration), inside

    def position(self, t: float) -> np.ndarray:
        """r(t) (2,) [m]."""
        return np.array(self._eval(0, self._local(t)[0]))

    def velocity(self, t: float) -> np.ndarray:
        """r'(t) (2,) [m/s]; 0 outside [t0, tf]."""
        tau, inside = self._local(t)
        return np.array(self._eval(1, tau)) if inside else np.zeros(2)

    def acceleration(self, t: float) -> np.ndarray:
        """r''(t) (2,) [m/s^2]; 0 outside [t0, tf]."""
        tau, inside = self._local(t)
        return np.array(self._eval(2, tau)) if inside else np.zeros(2)

    def speed(self, t: float) -> float:
        """||r'(t)|| [m/s]."""
        return float(np.hypot(*self.velocity(t)))

    def theta_r(self, t: float) -> float:
        """Reference heading atan2(y', x') [rad]; the geometric tangent where the speed is ~0."""
        vel = self._eval(1, self._local(t)[0])
        if math.hypot(vel[0], vel[1]) > _V_EPS:
            return math.atan2(vel[1], vel[0])
        tau = self._local(t)[0]
        return float(self.headings[min(int(np.searchsorted(self.times, tau)), self.headings.size - 1)])

    def omega_r(self, t: float) -> float:
        """Reference angular velocity (x' y'' - y' x'') / ||r'||^2 [rad/s]; 0 where the speed is ~0."""
        vel, acc = self.velocity(t), self.acceleration(t)
        speed2 = float(vel @ vel)
        if speed2 <= _V_EPS**2:
            return 0.0
        return float(vel[0] * acc[1] - vel[1] * acc[0]) / speed2

    def a_r(self, t: float) -> float:
        """Signed tangential acceleration r'' . r' / ||r'|| [m/s^2]; 0 where the speed is ~0."""
        vel, acc = self.velocity(t), self.acceleration(t)
        speed = math.hypot(vel[0], vel[1])
        return float(vel @ acc) / speed if speed > _V_EPS else 0.0

    def kinematics(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """position, velocity, acceleration (m, 2) and theta_r, omega_r (m,) at many absolute times (m,), by the
        rules of the scalar queries (one vectorised spline evaluation each: the MPC samples its whole horizon)."""
        rel = np.asarray(times, dtype=float) - self.t0
        tau = np.clip(rel, 0.0, self._duration)
        inside = ((rel >= 0.0) & (rel <= self._duration))[:, None]
        pos = self._spline(tau)
        vel_raw = self._d1(tau)
        vel = np.where(inside, vel_raw, 0.0)
        acc = np.where(inside, self._d2(tau), 0.0)
        moving = np.hypot(vel_raw[:, 0], vel_raw[:, 1]) > _V_EPS
        rest = self.headings[np.minimum(np.searchsorted(self.times, tau), self.headings.size - 1)]
        theta = np.where(moving, np.arctan2(vel_raw[:, 1], vel_raw[:, 0]), rest)
        speed2 = vel[:, 0] ** 2 + vel[:, 1] ** 2
        turning = speed2 > _V_EPS**2
        cross = vel[:, 0] * acc[:, 1] - vel[:, 1] * acc[:, 0]
        omega = np.where(turning, cross / np.where(turning, speed2, 1.0), 0.0)
        return pos, vel, acc, theta, omega

    def positions_at(self, times: np.ndarray) -> np.ndarray:
        """r at many absolute times (m,) -> (m, 2) [m], clamped to [t0, tf]."""
        return self._spline(np.clip(np.asarray(times, dtype=float) - self.t0, 0.0, self.duration))

    def flagged(self) -> Trajectory:
        """The same trajectory marked as a fallback."""
        return Trajectory(self.t0, self.times, self.positions, self.headings, *self._ends, fallback=True)

    def sample(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """(absolute times (m,), positions (m, 2)) every dt [s] over [t0, tf], end included."""
        tau = np.append(np.arange(0.0, self.duration, dt), self.duration)
        return self.t0 + tau, self._spline(tau)

    @classmethod
    def from_samples(
        cls, t0: float, times: np.ndarray, positions: np.ndarray, fallback: bool = False
    ) -> Trajectory:
        """A trajectory through (times, positions) with natural ends; headings from finite differences."""
        positions = np.asarray(positions, dtype=float)
        tangent = np.gradient(positions, axis=0)
        return cls(t0, times, positions, np.arctan2(tangent[:, 1], tangent[:, 0]), fallback=fallback)


@dataclass(frozen=True)
class SpeedLimits:
    """Limits of the velocity profile along a path.

    v_max: cruise speed [m/s]; a_max: tangential acceleration and braking [m/s^2];
    a_lat_max: lateral acceleration, v <= sqrt(a_lat_max / |kappa|) [m/s^2]; omega_max: v |kappa| <= omega_max
    [rad/s].
    """

    v_max: float
    a_max: float
    a_lat_max: float
    omega_max: float


def speed_profile(s: np.ndarray, kappa: np.ndarray, v0: float, v_end: float, limits: SpeedLimits) -> np.ndarray:
    """Speeds (n,) [m/s] at arc lengths s (n,): curvature limits, then forward (accelerate) and backward (brake)
    passes under a_max; starts at v0 (capped by the cruise speed) and ends at <= v_end."""
    curv = np.maximum(np.abs(kappa), 1e-9)
    v_lim = np.minimum(np.minimum(limits.v_max, np.sqrt(limits.a_lat_max / curv)), limits.omega_max / curv)
    ds = np.diff(s).tolist()
    lim = v_lim.tolist()
    v = [0.0] * len(lim)
    v[0] = min(max(v0, 0.0), limits.v_max)
    two_a = 2.0 * limits.a_max
    for i, step in enumerate(ds):  # forward: reachable from the start (plain floats: ~10x faster than numpy)
        v[i + 1] = min(lim[i + 1], math.sqrt(v[i] * v[i] + two_a * step))
    v[-1] = min(v[-1], max(v_end, 0.0))
    for i in range(len(ds) - 1, -1, -1):  # backward: able to slow for what comes
        v[i] = min(v[i], math.sqrt(v[i + 1] * v[i + 1] + two_a * ds[i]))
    return np.asarray(v)


def time_parametrise(
    t0: float,
    points: np.ndarray,
    s: np.ndarray,
    heading: np.ndarray,
    v: np.ndarray,
    horizon: float,
    dt: float,
    fallback: bool = False,
) -> Trajectory:
    """Trajectory along the dense path (points, s, heading) with speed profile v, cut at `horizon` [s].

    Between path samples the acceleration is constant, s(t) = s_i + v_i tau + a_i tau^2 / 2; the result is
    sampled every dt [s] and fitted by a clamped cubic spline in time (C2), with the end velocities imposed.
    """
    ds = np.diff(s)
    if s[-1] < 1e-6 or ds.size == 0:  # already there: a reference at rest
        pts = np.repeat(points[:1], 2, axis=0)
        return Trajectory(t0, np.array([0.0, dt]), pts, heading[[0, 0]], np.zeros(2), np.zeros(2), fallback)
    seg_t = 2.0 * ds / np.maximum(v[:-1] + v[1:], 1e-9)
    t_nodes = np.concatenate([[0.0], np.cumsum(seg_t)])
    accel = (v[1:] ** 2 - v[:-1] ** 2) / (2.0 * np.maximum(ds, 1e-12))
    t_end = min(float(t_nodes[-1]), horizon)
    times = np.append(np.arange(0.0, t_end - 0.25 * dt, dt), t_end) if t_end > dt else np.array([0.0, t_end])
    k = np.clip(np.searchsorted(t_nodes, times, side="right") - 1, 0, ds.size - 1)
    tau = times - t_nodes[k]
    s_t = np.minimum(s[k] + v[k] * tau + 0.5 * accel[k] * tau**2, s[-1])
    v_t = np.maximum(v[k] + accel[k] * tau, 0.0)
    unwrapped = np.unwrap(heading)
    positions = np.column_stack([np.interp(s_t, s, points[:, 0]), np.interp(s_t, s, points[:, 1])])
    head_t = np.interp(s_t, s, unwrapped)
    ends = [v_t[i] * np.array([math.cos(head_t[i]), math.sin(head_t[i])]) for i in (0, -1)]
    return Trajectory(t0, times, positions, head_t, ends[0], ends[1], fallback)
