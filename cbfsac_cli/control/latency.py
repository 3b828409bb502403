"""The commands in flight: where the robot will be when the command chosen now reaches its wheels.

A command decided at t acts from t + L (L = robot.latency_s) for one control period. Over [t, t + L] the wheels
still execute the commands sent in the last L seconds, so a controller that plans from the pose estimate at t
plans its first input from a state the robot has already left: at 2 m/s and L = 0.1 s, 0.2 m. The compensation
(a Smith predictor): roll the nominal model forward over the commands in flight and act on the state at arrival.
The same nominal model the controllers keep (the unicycle, the speed ramping toward each speed command at
robot.a_max, the turn rate at once); the robot's departures from it are the model spread's, not corrected.

Pure: numpy only.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

#: Integration step of the prediction [s]: 4 steps per 0.1 s period; the unicycle arc error at 1.8 rad/s and
#: 2 m/s over 0.1 s is then below 1 mm.
PREDICTION_STEP_S: float = 0.025


def drive_command(v_base: float, u: tuple[float, float], dt: float, a_max: float, omega_max: float,
                  v_min: float, v_max: float, v_floor: float | None = None) -> tuple[float, float]:
    """The drive's (speed command [m/s], turn rate [rad/s]) for u = [a, omega] over one period dt [s], built on
    the speed v_base [m/s]: a within +-a_max, omega within +-omega_max, v_base + a dt within [v_min, v_max]
    (v_floor [m/s]: a lower speed limit for this period, a manoeuvre backing up). The simulated drive and the
    commands-in-flight record both use it, so the prediction builds on the command the wheels get."""
    a = min(max(float(u[0]), -a_max), a_max)
    omega = min(max(float(u[1]), -omega_max), omega_max)
    low = v_min if v_floor is None else min(v_min, v_floor)
    return min(max(v_base + a * dt, low), v_max), omega


@dataclass(frozen=True)
class Command:
    """One command sent to the drive: at t_sent [s], speed command v [m/s] and turn rate omega [rad/s], held for
    one control period from t_sent + latency."""

    t_sent: float
    v: float
    omega: float


class CommandsInFlight:
    """The last commands sent, enough to cover the latency; `arrival(x, t)` predicts the state [x, y, theta, v]
    [m, m, rad, m/s] at t + latency_s from the estimate x at t. latency_s = 0: arrival(x, t) is x."""

    def __init__(self, latency_s: float, period_s: float, a_max: float) -> None:
        self.latency_s = latency_s
        self.period_s = period_s
        self.a_max = a_max
        self._sent: deque[Command] = deque(maxlen=int(math.ceil(latency_s / period_s)) + 1)

    def reset(self) -> None:
        """Nothing in flight: the drive holds the robot at rest until the first command arrives."""
        self._sent.clear()

    def send(self, t: float, v: float, omega: float) -> None:
        """Record the command sent at t [s]: speed command v [m/s], turn rate omega [rad/s]."""
        self._sent.append(Command(t, v, omega))

    def arrival(self, x: np.ndarray, t: float) -> np.ndarray:
        """The state at t + latency_s under the commands in flight, from the estimate x at t (a copy)."""
        state = np.array(x, dtype=float)
        if self.latency_s <= 0.0:
            return state
        end, now = t + self.latency_s, t
        for command in self._segments(t, end):
            start, stop, v_cmd, omega = command
            if start > now:  # no command at the wheels yet: the drive holds zero
                state = self._advance(state, now, start, 0.0, 0.0)
            state = self._advance(state, max(start, now), stop, v_cmd, omega)
            now = stop
        if now < end:
            state = self._advance(state, now, end, 0.0, 0.0)
        return state

    def _segments(self, t: float, end: float) -> list[tuple[float, float, float, float]]:
        """(start, stop, v, omega) of each command at the wheels within [t, end], in time order."""
        out = []
        for c in self._sent:
            start = max(t, c.t_sent + self.latency_s)
            stop = min(end, c.t_sent + self.latency_s + self.period_s)
            if stop > start + 1e-12:
                out.append((start, stop, c.v, c.omega))
        return out

    def _advance(self, state: np.ndarray, t0: float, t1: float, v_cmd: float, omega: float) -> np.ndarray:
        """The unicycle from t0 to t1 [s], the speed moving toward v_cmd at a_max, the heading at omega."""
        span = t1 - t0
        if span <= 0.0:
            return state
        n = max(1, int(math.ceil(span / PREDICTION_STEP_S - 1e-9)))
        h = span / n
        x, y, theta, v = (float(s) for s in state)
        for _ in range(n):
            v_next = v + min(max(v_cmd - v, -self.a_max * h), self.a_max * h)
            v_mid, theta_mid = 0.5 * (v + v_next), theta + 0.5 * omega * h
            x += v_mid * math.cos(theta_mid) * h
            y += v_mid * math.sin(theta_mid) * h
            theta += omega * h
            v = v_next
        return np.array([x, y, math.atan2(math.sin(theta), math.cos(theta)), v])
