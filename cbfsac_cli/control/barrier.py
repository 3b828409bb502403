"""The ZCBF h(x) behind one object: its value, gradient, Lie derivatives, batched forms, the MPC's rows and the
recovery outside the safe set. A new barrier form is one subclass and a value of `zcbf.form`.

State x = [x, y, theta, v] [m, m, rad, m/s], input u = [a, omega] (eq:unicycle_dynamics). Every form is a
function of the distance field d_o [m]; `Barrier.linearise` gives h and its gradient at many states from the
field, which is all the MPC's discrete rows and the episode loop need. The point forms (`PointBarrier`) read
the field at the robot's centre only (d_o, grad d_o [-], its Hessian [1/m]), passed in as samples so the caller
queries the ESDF once; they also give the continuous-time rows. Three forms:

* `PaperBarrier` (eq:h_func_def): h = (d_o - r_v) exp(grad d_o . e_theta - v d1). Every input gradient carries
  the factor (d_o - r_v), so on the boundary L_g h = 0 and the ZCBF condition loses its authority exactly where it
  is needed; a smaller alpha then makes the condition infeasible sooner, not safer (issue 11's traces).
* `BrakingBarrier`: h = d_o - r_v - sigma(c) (v t_r + v^2 / (2 a_b)), c = -grad d_o . e_theta the closing cosine
  and sigma a smooth positive part (sigma(c) = (c + sqrt(c^2 + eps^2)) / 2 >= max(c, 0), eps = 0.1).
  sigma(c) (v t_r + v^2 / (2 a_b)) is the distance the robot covers toward the obstacle while the drive reacts
  (t_r [s]) and then brakes at a_b along its heading, so h >= 0 says "braking from here stops outside the r_v
  boundary". Its input gradient dh/dv = -sigma(c) (t_r + v / a_b) does not vanish on the boundary, and full
  braking at a_max > a_b gives h_dot >= (a_max / a_b - 1) v c >= 0 against a wall while closing in: the
  ZCBF condition stays feasible for every alpha >= 0, so a smaller alpha only removes admissible inputs (safer),
  never makes the condition infeasible sooner. h is smooth in x for a smooth d_o, but c is read from the nearest
  obstacle's direction, which turns at once where the nearest obstacle changes (passing a wall end, entering a
  gap): h then falls by up to v t_r + v^2 / (2 a_b) in one step, more than any input can answer (traced: 60 % of
  the infeasible MPC cycles at alpha = 1).
* `StoppingBarrier` (default): h = softmin_i d_o(p + s_i L(v) e_theta) - r_v over K points s_i = 0 .. 1 of the
  stopping path, L(v) = v t_r + v^2 / (2 a_b): the least clearance of the straight path the robot covers while
  it reacts and brakes. d_o is continuous, so h is too, whatever obstacle is nearest; full braking shrinks the
  stopping path into a part of itself (L(v) falls faster than v dt moves its start when a_max > a_b), so it
  never lowers the least clearance along it: the condition stays satisfiable at every alpha >= 0. At rest
  h = d_o - r_v. Its gradient needs only grad d_o at the K points (no Hessian). With a capsule footprint
  (half_length l > 0) the points run from -l to l + L(v) along the heading and r_v is the capsule's radius.

Pure: numpy and control/stopping_kernels.py (numba).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod

import numpy as np

from cbfsac_cli.control.stopping_kernels import softmin_h, stopping_points
from cbfsac_cli.control.unicycle import linearise_dynamics, predict_step
from cbfsac_cli.geometry.field import DistanceField, FieldSample, bounded_curvature, field_samples

#: [m/s]: below this speed a state outside C need only not lose h (see Barrier.rate).
CRAWL_SPEED = 0.2
#: [s]: step along the state velocity F for the Hessian-vector product of h in the continuous MPC rows.
_FD_STEP = 1e-6

Columns = list[np.ndarray]


def _lie(x: np.ndarray, dh: np.ndarray) -> tuple[float, np.ndarray]:
    """(L_f h, L_g h [a, omega]) from grad h (4,) at state x: f = [v e_theta, 0, 0], g routes a -> v, omega -> theta."""
    v = float(x[3])
    return float(v * (dh[0] * math.cos(x[2]) + dh[1] * math.sin(x[2]))), np.array([dh[3], dh[2]])


class Barrier(ABC):
    """A ZCBF h(x) of the unicycle state and the distance field. r_v: radius of the safe set C [m].

    A form gives `linearise` (h and grad h at many states from the field); one state's h and Lie derivatives,
    the MPC's discrete rows and the recovery are derived here once.
    """

    name: str = ""
    #: The ZCBF condition still points toward C below h = 0 (not so for the paper's form, whose derivatives
    #: change sign with d_o - r_v): controllers may then filter there instead of applying `recovery_input`.
    meaningful_below_zero: bool = True

    def __init__(self, r_v: float, recovery_rate: float = 0.0) -> None:
        """r_v [m]; recovery_rate [1/s]: the extended class-K function's slope below h = 0 (see `rate`)."""
        self.r_v = float(r_v)
        self.recovery_rate = float(recovery_rate)

    @abstractmethod
    def linearise(self, x: np.ndarray, field: DistanceField) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(h (n,) [m], grad h (n, 4) [-, -, m/rad, s], reach (n,) [m]) at states x (n, 4) in `field`; reach is the
        least d_o the value was read from (rows where it is in the ESDF's saturation band are dropped)."""

    def evaluate(self, x: np.ndarray, field: DistanceField,
                 sample: FieldSample | None = None) -> tuple[float, float, np.ndarray]:
        """(h [m], L_f h [m/s], L_g h (2,) ordered [a, omega] [s, m/rad]) at one state along
        eq:unicycle_dynamics. `sample`: the field at the centre, when the caller has it already.

        f = [v e_theta, 0, 0] gives L_f h = v (dh/dp . e_theta); g routes a -> v and omega -> theta.
        """
        h, grad, _ = self.linearise(np.asarray(x, dtype=float)[None], field)
        return float(h[0]), *_lie(x, grad[0])

    def rate(self, h: np.ndarray | float, alpha: float, v: np.ndarray | float = 1.0) -> np.ndarray:
        """Slope of the extended class-K function alpha_e(h) = rate h [1/s]: alpha where h >= 0, recovery_rate
        (the same for every alpha) below 0. A linear alpha_e asks a state pushed outside C (a newly sensed
        obstacle, the drive's lag) to return at alpha |h|: the smaller alpha, the weaker the push back, so the
        cautious end collides more, and the larger alpha, the more often no input can return that fast. With one
        slope below 0 the admissible inputs of a smaller alpha are a subset of those of a larger one in every
        state. At a crawl (v [m/s] below CRAWL_SPEED) the slope is 0, h must only not fall: standing still then
        meets the condition, where a robot at rest just inside the margin was otherwise infeasible every cycle
        for 100 s (traced)."""
        below = np.where(np.asarray(v) > CRAWL_SPEED, self.recovery_rate, 0.0)
        return np.where(np.asarray(h) < 0.0, below, alpha)

    # ------------------------------------------------------------------------------------------ derived
    def outside(self, d_o: float) -> bool:
        """The centre is within r_v of an obstacle (r_v here: the barrier's radius, the robot's plus the sensing
        margin): the robot has left C geometrically (d_o [m])."""
        return d_o < self.r_v

    # ------------------------------------------------------------------------------------------ MPC rows
    def discrete_rows(self, x: np.ndarray, h_lin: np.ndarray, grad_lin: np.ndarray, alpha: float,
                      dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(b_x (n, 4), b_x' (n, 4), rhs (n,)) of the discrete-time ZCBF h(x_{k+1}) - (1 - rate_k dt) h(x_k) >= 0
        over stages k = 0..n-1 (rate_k from `rate` at h(x_k); alpha [1/s], dt [s]), each h linearised with its
        gradient at the n + 1 states x (n+1, 4): h_lin (n+1,) and grad_lin (n+1, 4) from `linearise`."""
        decay = self.decay(h_lin[:-1], alpha, x[:-1, 3], dt)
        affine = h_lin - np.einsum("ki,ki->k", grad_lin, x)  # h(x) ~ grad . x + affine
        return -decay[:, None] * grad_lin[:-1], grad_lin[1:].copy(), -affine[1:] + decay * affine[:-1]

    # ------------------------------------------------------------------------------------------ PD row
    def decay(self, h: np.ndarray | float, alpha: float, v: np.ndarray | float, dt: float) -> np.ndarray:
        """The discrete-time condition's factor 1 - rate dt over dt [s] (h(x_{k+1}) >= factor h(x_k)), floored at 0:
        a larger rate would let h change sign, so the row then asks h(x_{k+1}) >= 0."""
        return np.maximum(0.0, 1.0 - self.rate(h, alpha, v) * dt)

    def one_step_target(self, h_now: float, alpha: float, v: float, dt: float) -> float:
        """target [m] of the discrete-time ZCBF over one control period at speed v [m/s]: decay x h(x_k)."""
        return float(self.decay(h_now, alpha, v, dt)) * float(h_now)

    def h_after(self, x: np.ndarray, u: np.ndarray, field: DistanceField, dt: float) -> np.ndarray | float:
        """h [m] after one midpoint-rule step of eq:unicycle_dynamics from x with u held for dt [s]: a float for
        one input u (2,), an array (m,) for m inputs u (m, 2) (one batched field query)."""
        u = np.asarray(u, dtype=float)
        x = np.broadcast_to(np.asarray(x, dtype=float), (*u.shape[:-1], 4))
        h = self.linearise(predict_step(x, u, dt).reshape(-1, 4), field)[0]
        return float(h[0]) if u.ndim == 1 else h

    def one_step_condition(self, x: np.ndarray, u: np.ndarray, field: DistanceField, target: float,
                           dt: float) -> tuple[float, np.ndarray]:
        """h(x_{k+1}) >= target linearised in the input at u [a, omega], in the ZCBF-QP's form lf + lg . u' >= 0
        (lf [m/s], lg (2,) [s, m/rad]): the finite differences of h over the step in place of the Lie
        derivatives. At 10 Hz and 2 m/s the continuous-time row, read at x_k, let the robot step out of C 38
        times in 25 episodes (traced, alpha 4): a step is 0.2 m, much of the stopping path's margin."""
        x = np.asarray(x, dtype=float)
        u = np.asarray(u, dtype=float)
        _, du, _ = linearise_dynamics(x[None], u[None], dt)
        h_next, grad_next, _ = self.linearise(predict_step(x, u, dt)[None], field)
        n = grad_next[0] @ du[0]  # d h(x_{k+1}) / d u: the input's authority over one step
        return (float(h_next[0]) - float(n @ u) - target) / dt, n / dt

    # ------------------------------------------------------------------------------------------ recovery
    def recovery_input(self, u_lambda: np.ndarray, x: np.ndarray, grad: np.ndarray, a_min: float, a_max: float,
                       omega_max: float) -> np.ndarray:
        """The input outside C (d_o < r_v, where the ZCBF condition has no meaning): keep only what moves the
        robot back out [a, omega]. u_Lambda's acceleration passes when driving forward opens the distance
        (grad d_o . e_theta > 0), else the robot brakes at a_min; its turn passes when it turns the heading away
        from the obstacle (omega grad d_o . e_perp > 0), else omega = 0. Not absorbing: a robot that strayed
        inside r_v (sensing bias, lag) can leave."""
        theta = float(x[2])
        along = float(grad[0] * math.cos(theta) + grad[1] * math.sin(theta))
        across = float(-grad[0] * math.sin(theta) + grad[1] * math.cos(theta))
        a = min(max(float(u_lambda[0]), a_min), a_max) if along > 0.0 else a_min
        w = min(max(float(u_lambda[1]), -omega_max), omega_max)
        return np.array([a, w if w * across > 0.0 else 0.0])


class PointBarrier(Barrier):
    """A barrier of the field at the robot's centre only: h(theta, v, d_o, grad d_o). Subclasses give h and grad h
    on 1-D columns; the sample-based forms, the batches and the continuous-time MPC rows are derived here."""

    def linearise(self, x: np.ndarray, field: DistanceField) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        d, grad, hess = field_samples(field, x[:, :2])
        return self.h_batch(x, d, grad), self.grad_h_batch(x, d, grad, bounded_curvature(d, hess)), d

    def evaluate(self, x: np.ndarray, field: DistanceField,
                 sample: FieldSample | None = None) -> tuple[float, float, np.ndarray]:
        # the raw Hessian at the centre (the MPC's rows clip it, see bounded_curvature)
        sample = field.sample(float(x[0]), float(x[1])) if sample is None else sample
        return self.h(x, sample), *self.lie_derivatives(x, sample)

    @abstractmethod
    def h_columns(self, cos_t: np.ndarray, sin_t: np.ndarray, v: np.ndarray, d: np.ndarray, gx: np.ndarray,
                  gy: np.ndarray) -> np.ndarray:
        """h [m] on columns (n,): cos / sin theta, v [m/s], d_o [m], grad d_o (gx, gy)."""

    @abstractmethod
    def grad_columns(self, cos_t: np.ndarray, sin_t: np.ndarray, v: np.ndarray, d: np.ndarray, gx: np.ndarray,
                     gy: np.ndarray, hxx: np.ndarray, hxy: np.ndarray, hyx: np.ndarray, hyy: np.ndarray) -> Columns:
        """[dh/dx, dh/dy, dh/dtheta, dh/dv] on columns, with the Hessian of d_o (hxx, hxy, hyx, hyy) [1/m]."""

    def h(self, x: np.ndarray, sample: FieldSample) -> float:
        """h(x) [m] at one state from the field sample at its position."""
        return float(self.h_batch(np.asarray(x, dtype=float)[None], np.array([float(sample.d)]),
                                  np.asarray(sample.grad, dtype=float)[None])[0])

    def grad_h(self, x: np.ndarray, sample: FieldSample) -> np.ndarray:
        """dh/dx (4,) = [dh/dx [-], dh/dy [-], dh/dtheta [m/rad], dh/dv [s]] at one state."""
        return self.grad_h_batch(np.asarray(x, dtype=float)[None], np.array([float(sample.d)]),
                                 np.asarray(sample.grad, dtype=float)[None],
                                 np.asarray(sample.hess, dtype=float)[None])[0]

    def lie_derivatives(self, x: np.ndarray, sample: FieldSample) -> tuple[float, np.ndarray]:
        """(L_f h [m/s], L_g h (2,) ordered [a, omega] [s, m/rad]) along eq:unicycle_dynamics.

        f = [v e_theta, 0, 0] gives L_f h = v (dh/dp . e_theta); g routes a -> v and omega -> theta.
        """
        return _lie(x, self.grad_h(x, sample))

    def h_batch(self, x: np.ndarray, d: np.ndarray, grad: np.ndarray) -> np.ndarray:
        """h at n states x (n, 4) from d (n,) [m] and grad (n, 2) -> (n,) [m]."""
        return self.h_columns(np.cos(x[:, 2]), np.sin(x[:, 2]), x[:, 3], d, grad[:, 0], grad[:, 1])

    def grad_h_batch(self, x: np.ndarray, d: np.ndarray, grad: np.ndarray, hess: np.ndarray) -> np.ndarray:
        """grad h at n states: x (n, 4), d (n,), grad (n, 2), hess (n, 2, 2) -> (n, 4)."""
        return np.stack(self.grad_columns(np.cos(x[:, 2]), np.sin(x[:, 2]), x[:, 3], d, grad[:, 0], grad[:, 1],
                                          hess[:, 0, 0], hess[:, 0, 1], hess[:, 1, 0], hess[:, 1, 1]), axis=1)

    # ------------------------------------------------------------------------------------------ MPC rows
    def continuous_rows(self, x: np.ndarray, u: np.ndarray, d: np.ndarray, grad: np.ndarray, hess: np.ndarray,
                        alpha: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(b_x (n, 4), b_u (n, 2), rhs (n,)): psi = L_f h + L_g h u + alpha_e(h) >= 0 linearised around each stage
        (x_k, u_k) as b_x x + b_u u >= rhs (the paper's OCP, eq:ocp_no_cbf; alpha [1/s], alpha_e as in `rate`).

        L_f h + L_g h u = grad h . F with F = f(x) + g u, so d psi/dx = Hess(h) F + J_F^T grad h + alpha grad h and
        d psi/du = L_g h. Hess(h) F is a forward difference of grad h along F, the field moved by its own
        second-order Taylor expansion (no extra ESDF query; d_o's third derivatives are neglected).
        """
        # 1-D columns throughout: a dozen (n, 4) einsums and stacks cost more than the arithmetic (n = 15).
        th, v, ua, uw = x[:, 2], x[:, 3], u[:, 0], u[:, 1]
        gx, gy = grad[:, 0], grad[:, 1]
        hxx, hxy, hyx, hyy = hess[:, 0, 0], hess[:, 0, 1], hess[:, 1, 0], hess[:, 1, 1]
        cos_t, sin_t = np.cos(th), np.sin(th)
        g = self.grad_columns(cos_t, sin_t, v, d, gx, gy, hxx, hxy, hyx, hyy)
        fx, fy = v * cos_t, v * sin_t  # F = f(x) + g u = [v cos, v sin, omega, a]
        h = self.h_columns(cos_t, sin_t, v, d, gx, gy)
        rate = self.rate(h, alpha, v)
        psi = g[0] * fx + g[1] * fy + g[2] * uw + g[3] * ua + rate * h
        dx, dy = _FD_STEP * fx, _FD_STEP * fy
        hdx, hdy = hxx * dx + hxy * dy, hyx * dx + hyy * dy
        d_ahead = d + gx * dx + gy * dy + 0.5 * (dx * hdx + dy * hdy)
        th_ahead, v_ahead = th + _FD_STEP * uw, v + _FD_STEP * ua
        ahead = self.grad_columns(np.cos(th_ahead), np.sin(th_ahead), v_ahead, d_ahead, gx + hdx, gy + hdy,
                                  hxx, hxy, hyx, hyy)
        bx = [(ahead[i] - g[i]) * (1.0 / _FD_STEP) + rate * g[i] for i in range(4)]
        bx[2] = bx[2] + v * (cos_t * g[1] - sin_t * g[0])  # J_F^T grad h: F depends on theta and v only
        bx[3] = bx[3] + cos_t * g[0] + sin_t * g[1]
        b_x = np.stack(bx, axis=1)
        lg = np.stack([g[3], g[2]], axis=1)
        rhs = -psi + bx[0] * x[:, 0] + bx[1] * x[:, 1] + bx[2] * th + bx[3] * v + g[3] * ua + g[2] * uw
        return b_x, lg, rhs


class PaperBarrier(PointBarrier):
    """eq:h_func_def: h = (d_o - r_v) exp(grad d_o . e_theta - v d1); d1 [s/m] with v d1 in (0, 1)."""

    name = "paper"
    meaningful_below_zero = False

    def __init__(self, r_v: float, d1: float, recovery_rate: float = 0.0) -> None:
        super().__init__(r_v, recovery_rate)
        self.d1 = float(d1)

    def h_columns(self, cos_t, sin_t, v, d, gx, gy):  # noqa: ANN001, ANN201 - see Barrier
        return (d - self.r_v) * np.exp(gx * cos_t + gy * sin_t - v * self.d1)

    def grad_columns(self, cos_t, sin_t, v, d, gx, gy, hxx, hxy, hyx, hyy):  # noqa: ANN001, ANN201
        # d/dp of (d - r_v) e^phi = e^phi (grad d + (d - r_v) H e_theta), since d phi/dp = H e_theta
        expo = np.exp(gx * cos_t + gy * sin_t - v * self.d1)
        me = (d - self.r_v) * expo
        return [expo * gx + me * (hxx * cos_t + hxy * sin_t), expo * gy + me * (hyx * cos_t + hyy * sin_t),
                me * (gy * cos_t - gx * sin_t), -me * self.d1]


#: Width of the smooth positive part of the closing cosine in the braking form [-].
_SIGMA_EPS = 0.1


class BrakingBarrier(PointBarrier):
    """h = d_o - r_v - sigma(c) (v t_r + v^2 / (2 a_b)): the margin left after reacting for t_r [s] and braking at
    a_b [m/s^2] (below the robot's |a| bound, so braking keeps authority to spare); c = -grad d_o . e_theta (see
    the module docstring)."""

    name = "braking"

    def __init__(self, r_v: float, a_brake: float, reaction_time: float = 0.0, recovery_rate: float = 0.0) -> None:
        super().__init__(r_v, recovery_rate)
        if a_brake <= 0.0 or reaction_time < 0.0:
            raise ValueError(f"need a_brake > 0 and reaction_time >= 0, got {a_brake}, {reaction_time}")
        self.a_brake, self.reaction_time = float(a_brake), float(reaction_time)

    def _stop(self, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(distance to stop along the heading [m], its derivative in v [s])."""
        return v * self.reaction_time + v * v / (2.0 * self.a_brake), self.reaction_time + v / self.a_brake

    def h_columns(self, cos_t, sin_t, v, d, gx, gy):  # noqa: ANN001, ANN201 - see Barrier
        c = -(gx * cos_t + gy * sin_t)
        sigma = 0.5 * (c + np.sqrt(c * c + _SIGMA_EPS * _SIGMA_EPS))
        return d - self.r_v - sigma * self._stop(v)[0]

    def grad_columns(self, cos_t, sin_t, v, d, gx, gy, hxx, hxy, hyx, hyy):  # noqa: ANN001, ANN201
        c = -(gx * cos_t + gy * sin_t)
        root = np.sqrt(c * c + _SIGMA_EPS * _SIGMA_EPS)
        sigma, dsigma = 0.5 * (c + root), 0.5 * (1.0 + c / root)
        stop, dstop = self._stop(v)
        q = dsigma * stop  # -dh/dc
        # dc/dp = -H e_theta, dc/dtheta = -grad d . e_perp
        return [gx + q * (hxx * cos_t + hxy * sin_t), gy + q * (hyx * cos_t + hyy * sin_t),
                q * (gy * cos_t - gx * sin_t), -sigma * dstop]


#: Points on the stopping path the stopping form reads d_o at (s = 0, 1/(K-1), .., 1) [-].
STOPPING_POINTS = 5
#: Temperature of the stopping form's soft minimum [m]: h lies within tau log K (0.03 m) above the least of the
#: K clearances, equal to it where they agree (at rest, or parallel to a wall), and is smooth where the least one
#: changes. The 0.03 m it may exceed the least by (the centre's clearance too, where the path ahead is clearer)
#: lies inside zcbf.sensing_margin (0.05 m). A weighting that never exceeds the centre's clearance (centre 1,
#: path 0.25) measured worse: MPC alpha 0.1 collisions 0.107 against 0.047, alpha 0.3 success 0.58 against 0.63.
SOFTMIN_SCALE = 0.02


#: Points the capsule footprint reads d_o at: its segment (2 l) is added to the stopping path, so more points keep
#: their spacing near the circle's (at 2 m/s and l = 0.126 m: 0.24 m, a lateral clearance overstated by < 0.03 m).
CAPSULE_POINTS = 7


class StoppingBarrier(Barrier):
    """h = softmin_i d_o(p + t_i e_theta) - r_v over points t_i from -l to l + L(v) [m] along the heading, L(v) = v
    t_r + v^2 / (2 a_b) for v > 0 (0 at rest): the least clearance of the region the footprint sweeps while the
    robot reacts and brakes (see the module docstring); t_r [s], a_b [m/s^2].

    half_length l [m]: 0 reads the centre's path, a disc of radius r_v (the paper's circumscribing circle); l > 0
    a capsule, the segment [-l, l] of the heading widened by r_v, which covers an oblong chassis with a smaller
    r_v (the Jackal's 0.508 x 0.430 m: r_v = 0.25 m at l = 0.126 m against the disc's 0.333 m), so it fits
    corridors the disc does not. h then depends on the heading at rest too: a turn that swings an end of the
    capsule toward an obstacle lowers h, which the discrete-time condition sees on the predicted state."""

    name = "stopping"

    def __init__(self, r_v: float, a_brake: float, reaction_time: float = 0.0, recovery_rate: float = 0.0,
                 points: int | None = None, softmin_scale: float = SOFTMIN_SCALE, half_length: float = 0.0) -> None:
        super().__init__(r_v, recovery_rate)
        points = (CAPSULE_POINTS if half_length > 0.0 else STOPPING_POINTS) if points is None else points
        if a_brake <= 0.0 or reaction_time < 0.0 or points < 2 or softmin_scale <= 0.0 or half_length < 0.0:
            raise ValueError(f"need a_brake > 0, reaction_time >= 0, points >= 2, softmin_scale > 0 and half_length "
                             f">= 0, got {a_brake}, {reaction_time}, {points}, {softmin_scale}, {half_length}")
        self.a_brake, self.reaction_time = float(a_brake), float(reaction_time)
        self.s = np.linspace(0.0, 1.0, int(points))
        self.tau = float(softmin_scale)
        self.half_length = float(half_length)

    def linearise(self, x: np.ndarray, field: DistanceField) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        # The points from the capsule's rear end to its front end at the stop (with l = 0, s_i L(v) exactly), d_o
        # and its gradient there in one batched query, then the soft minimum: control/stopping_kernels.py.
        points, reach, cos_t, sin_t, dlength = stopping_points(np.ascontiguousarray(x, dtype=float), self.s,
                                                               self.half_length, self.reaction_time, self.a_brake)
        d, grad, _ = field_samples(field, points)
        return softmin_h(np.ascontiguousarray(d, dtype=float), np.ascontiguousarray(grad, dtype=float), reach,
                         cos_t, sin_t, dlength, self.s, self.tau, self.r_v)


def capsule_half_length(length: float, width: float, radius: float) -> float:
    """l [m] of the shortest capsule of radius `radius` [m] around the heading that covers a length x width [m]
    chassis centred on the robot: its corners (L/2, W/2) lie on the end caps, l = L/2 - sqrt(r^2 - (W/2)^2);
    0 where the radius circumscribes the chassis (a disc)."""
    if radius < 0.5 * width:
        raise ValueError(f"a capsule of radius {radius} m cannot cover a chassis {width} m wide")
    return max(0.0, 0.5 * length - math.sqrt(radius * radius - 0.25 * width * width))


def make_barrier(form: str, r_v: float, d1: float, a_brake: float, reaction_time: float = 0.0,
                 recovery_rate: float = 0.0, half_length: float = 0.0) -> Barrier:
    """The barrier of `zcbf.form`: "stopping" (default), "braking" or "paper" (eq:h_func_def). half_length [m]:
    the capsule footprint's (stopping form only; the point forms read the centre, a disc of radius r_v)."""
    if form == "stopping":
        return StoppingBarrier(r_v, a_brake, reaction_time, recovery_rate, half_length=half_length)
    if form == "braking":
        return BrakingBarrier(r_v, a_brake, reaction_time, recovery_rate)
    if form == "paper":
        return PaperBarrier(r_v, d1, recovery_rate)
    raise ValueError(f"unknown barrier form {form!r} (known: stopping, braking, paper)")
