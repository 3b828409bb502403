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
