"""Second-order unicycle (paper eq:unicycle_dynamics).

State x = [x, y, theta, v] [m, m, rad, m/s]; input u = [a, omega] [m/s^2, rad/s].
x_dot = f(x) + g(x) u, f = [v cos(theta), v sin(theta), 0, 0]; g maps a -> v_dot and omega -> theta_dot.

Every motion of it is computed here: the prediction model (predict_step, its linearisation, `rollout` over an
input sequence: the MPC, the barrier's one-step condition, the certificate), the exact arcs of a held speed and
turn rate (`arcs`: the deadlock manoeuvres, which command v itself), and `step`, the accurate RK4 reference the
tests and benches hold the models against.

Pure: numpy and math only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cbfsac_cli.geometry.angles import wrap_angle  # the one wrap; control modules import it from here

STATE_DIM = 4
INPUT_DIM = 2

# Constant input matrix: column 0 (a) drives v (index 3), column 1 (omega) drives theta (index 2).
_G = np.array([[0.0, 0.0], [0.0, 0.0], [0.0, 1.0], [1.0, 0.0]])


@dataclass(frozen=True)
class InputBounds:
    """Box on u = [a, omega] and the speed range the robot may reach.

    a_min, a_max: linear acceleration limits [m/s^2] (a_min < 0 < a_max).
    omega_max: |omega| limit [rad/s].
    v_min, v_max: speed limits [m/s] (the Jackal drives forward only: v_min = 0).
    """

    a_min: float
    a_max: float
    omega_max: float
    v_min: float
    v_max: float

    @property
    def lower(self) -> np.ndarray:
        """Lower corner of the input box [a_min, -omega_max]."""
        return np.array([self.a_min, -self.omega_max])

    @property
    def upper(self) -> np.ndarray:
        """Upper corner of the input box [a_max, omega_max]."""
        return np.array([self.a_max, self.omega_max])


def f(x: np.ndarray) -> np.ndarray:
    """Drift f(x) (4,) [m/s, m/s, rad/s, m/s^2]."""
    return np.array([x[3] * np.cos(x[2]), x[3] * np.sin(x[2]), 0.0, 0.0])


def g(x: np.ndarray) -> np.ndarray:
    """Input matrix g(x) (4, 2); constant for this model."""
    return _G.copy()


def dynamics(x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """x_dot = f(x) + g(x) u (4,)."""
    return np.array([x[3] * np.cos(x[2]), x[3] * np.sin(x[2]), u[1], u[0]])


def clip_input(u: np.ndarray, bounds: InputBounds) -> np.ndarray:
    """u clipped to the input box [a_min, a_max] x [-omega_max, omega_max]."""
    return np.clip(np.asarray(u, dtype=float), bounds.lower, bounds.upper)


def speed_limited_accel(v: float, a: float, dt: float, bounds: InputBounds) -> float:
    """The acceleration [m/s^2] that keeps v + a dt inside [v_min, v_max] (so the robot never reverses)."""
    # min(max()) as np.clip does, on floats: the MPC's rollout calls this per stage
    return min(max(float(a), (bounds.v_min - v) / dt), (bounds.v_max - v) / dt)


def step(x: np.ndarray, u: np.ndarray, dt: float, method: str = "rk4") -> np.ndarray:
    """State after holding u for dt [s] ("euler" or "rk4"); theta wrapped to [-pi, pi).

    u is applied as given (clip it first with `clip_input`); with a constant u the unicycle arc has no closed
    form in v(t), so RK4 is the accurate choice and Euler the cheap one used inside rollouts.
    """
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    if method == "euler":
        nxt = x + dt * dynamics(x, u)
    elif method == "rk4":
        k1 = dynamics(x, u)
        k2 = dynamics(x + 0.5 * dt * k1, u)
        k3 = dynamics(x + 0.5 * dt * k2, u)
        k4 = dynamics(x + dt * k3, u)
        nxt = x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    else:
        raise ValueError(f"unknown integration method {method!r} (use 'euler' or 'rk4')")
    nxt[2] = float(wrap_angle(nxt[2]))
    return nxt


# ----------------------------------------------------------------------------------------------- prediction model
def predict_step(x: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
    """Midpoint-rule unicycle step for (..., 4) states and (..., 2) inputs, dt [s]."""
    speed = x[..., 3] + 0.5 * dt * u[..., 0]
    heading = x[..., 2] + 0.5 * dt * u[..., 1]
    return np.stack(
        [
            x[..., 0] + dt * speed * np.cos(heading),
            x[..., 1] + dt * speed * np.sin(heading),
            x[..., 2] + dt * u[..., 1],
            x[..., 3] + dt * u[..., 0],
        ],
        axis=-1,
    )


def linearise_dynamics(x: np.ndarray, u: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A (n,4,4), B (n,4,2), c (n,4)) with predict_step(x', u') ~ A x' + B u' + c around each (x_k, u_k)."""
    n = x.shape[0]
    speed = x[:, 3] + 0.5 * dt * u[:, 0]
    heading = x[:, 2] + 0.5 * dt * u[:, 1]
    cos_h, sin_h = np.cos(heading), np.sin(heading)
    a = np.tile(np.eye(4), (n, 1, 1))
    a[:, 0, 2], a[:, 0, 3] = -dt * speed * sin_h, dt * cos_h
    a[:, 1, 2], a[:, 1, 3] = dt * speed * cos_h, dt * sin_h
    b = np.zeros((n, 4, 2))
    b[:, 0, 0], b[:, 0, 1] = 0.5 * dt * dt * cos_h, -0.5 * dt * dt * speed * sin_h
    b[:, 1, 0], b[:, 1, 1] = 0.5 * dt * dt * sin_h, 0.5 * dt * dt * speed * cos_h
    b[:, 2, 1], b[:, 3, 0] = dt, dt
    c = predict_step(x, u, dt) - np.einsum("kij,kj->ki", a, x) - np.einsum("kij,kj->ki", b, u)
    return a, b, c


# ----------------------------------------------------------------------------------------------- rollouts
def feasible_accel(v: float, a: float, dt: float, bounds: InputBounds) -> float:
    """a [m/s^2] kept in the speed range where the box allows; the box [a_min, a_max] wins when both cannot hold."""
    # min(max()) on floats, as np.clip computes it: the rollout calls this per stage
    return min(max(speed_limited_accel(v, a, dt, bounds), bounds.a_min), bounds.a_max)


def rollout(
    x0: np.ndarray, inputs: np.ndarray, dt: float, bounds: InputBounds
) -> tuple[np.ndarray, np.ndarray]:
    """(states (n+1, 4), inputs (n, 2)): inputs [a, omega] clipped to the box and to the speed range, then
    predicted by the midpoint rule of predict_step, one stage after another (the MPC's prediction model)."""
    used = np.clip(np.asarray(inputs, dtype=float), bounds.lower, bounds.upper)
    x, y, th, v = (float(c) for c in np.asarray(x0, dtype=float))
    states = [(x, y, th, v)]
    accel = used[:, 0].tolist()
    omega = used[:, 1].tolist()
    for k in range(used.shape[0]):  # plain floats: predict_step on one state costs ~20x more in numpy calls
        a = feasible_accel(v, accel[k], dt, bounds)
        accel[k] = a
        speed, heading = v + 0.5 * dt * a, th + 0.5 * dt * omega[k]
        x, y = x + dt * speed * math.cos(heading), y + dt * speed * math.sin(heading)
        th, v = th + dt * omega[k], v + dt * a
        states.append((x, y, th, v))
    used[:, 0] = accel
    return np.array(states), used


def arcs(x: np.ndarray, v: float, omega: float, steps: int, dt: float) -> np.ndarray:
    """States (steps, 4) [x, y, theta, v] after each of `steps` periods dt [s] of the speed v [m/s] and turn rate
    omega [rad/s] held from x (exact arcs): the deadlock manoeuvres' commands (control.unstick), which set v itself."""
    k = np.arange(1, steps + 1) * dt
    theta = x[2] + omega * k
    if abs(omega) > 1e-9:
        px = x[0] + v / omega * (np.sin(theta) - math.sin(x[2]))
        py = x[1] - v / omega * (np.cos(theta) - math.cos(x[2]))
    else:
        px, py = x[0] + v * k * math.cos(x[2]), x[1] + v * k * math.sin(x[2])
    return np.stack([px, py, theta, np.full(steps, v)], axis=1)
