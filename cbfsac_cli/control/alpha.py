"""Where the class-K gain alpha of the ZCBF comes from, one value per control cycle.

The episode runner holds one `AlphaSource`: `reset()` at the start of an episode returns alpha(0), and
`alpha(s, dt)` each cycle returns the alpha to use now. Implementations here: `NoCBF` (the filter is off) and
`ConstantAlpha` (the fixed-alpha baseline); the SAC source (rl/) integrates the policy's alpha_dot.

Pure: numpy only.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np


class AlphaSource(Protocol):
    """A provider of alpha(t) [1/s for the ZCBF-QP; per stage for the MPC's discrete barrier].

    enabled: False when the ZCBF filter must be skipped altogether (the no-ZCBF baseline).
    """

    enabled: bool

    def reset(self) -> float:
        """Start an episode; returns alpha(0)."""
        ...

    def alpha(self, s: np.ndarray, dt: float) -> float:
        """alpha for this cycle, given the paper's state s = [theta v a omega d_o gamma_d rho alpha h] (9,)
        and the control period dt [s]."""
        ...


class NoCBF:
    """No safety filter: `enabled` is False and alpha is +inf (a constraint that never binds for h > 0).

    Callers must test `enabled` rather than pass inf to a filter: with h < 0, alpha h is -inf.
    """

    enabled = False

    def reset(self) -> float:
        return math.inf

    def alpha(self, s: np.ndarray, dt: float) -> float:
        return math.inf


class ConstantAlpha:
    """The constant-alpha baseline (paper: 4.0 /s for PD, 0.5 for the MPC)."""

    enabled = True

    def __init__(self, value: float) -> None:
        if not value > 0.0:
            raise ValueError(f"alpha must be positive, got {value}")
        self.value = float(value)

    def reset(self) -> float:
        return self.value

    def alpha(self, s: np.ndarray, dt: float) -> float:
        return self.value


class ContactTimeSchedule:
    """The hand schedule (`--cbf schedule`): alpha from the time to contact the robot senses,
    tau = (d_o - r_v) / max(v, v_floor) [s] (d_o, v: s[4], s[1] of the paper's state),

        alpha(tau) = alpha_near (alpha_far / alpha_near) ^ clip(tau / time_far, 0, 1)

    geometric between alpha_near (tau = 0: fast and close, caution) and alpha_far (tau >= time_far: slow or far,
    where a small alpha only makes the robot creep and deadlock), because alpha's useful range spans decades.
    Three parameters (zcbf.<controller>.schedule_*).
    """

    enabled = True
    #: [m/s]: speeds below this count as this, so a robot at rest has a finite, large tau.
    v_floor = 0.05

    def __init__(self, alpha_near: float, alpha_far: float, time_far: float, r_v: float) -> None:
        if not (alpha_near > 0.0 and alpha_far > 0.0 and time_far > 0.0):
            raise ValueError("schedule alphas and time_far must be positive")
        self.alpha_near, self.alpha_far = float(alpha_near), float(alpha_far)
        self.time_far, self.r_v = float(time_far), float(r_v)

    def value(self, d_o: float, v: float) -> float:
        """alpha [1/s] at distance d_o [m] to the nearest sensed obstacle and speed v [m/s]."""
        tau = max(d_o - self.r_v, 0.0) / max(v, self.v_floor)
        frac = min(tau / self.time_far, 1.0)
        return self.alpha_near * (self.alpha_far / self.alpha_near) ** frac

    def reset(self) -> float:
        return self.alpha_far

    def alpha(self, s: np.ndarray, dt: float) -> float:
        return self.value(float(s[4]), float(s[1]))
