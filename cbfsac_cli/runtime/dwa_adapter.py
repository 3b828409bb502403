"""DWA (Fox et al. 1997) as a Controller for the episode loop: the baseline row of Table I, no ZCBF."""

from __future__ import annotations

import time

import numpy as np

from cbfsac_cli.config import Config
from cbfsac_cli.control.dwa import dwa_control
from cbfsac_cli.runtime import params
from cbfsac_cli.runtime.controllers import ControlStep, Perception


class DWAController:
    """Samples the dynamic window on the sensed distance field, heading for the planner's path."""

    name = "dwa"

    def __init__(self, cfg: Config) -> None:
        self.params = params.dwa_params(cfg)
        self.bounds = params.input_bounds(cfg)
        self._omega_prev = 0.0
        self._last: tuple[np.ndarray, float] | None = None

    def reset(self) -> None:
        self._omega_prev = 0.0
        self._last = None

    def nominal(self, p: Perception) -> np.ndarray:
        start = time.perf_counter()
        u, _ = dwa_control(p.x, self._omega_prev, p.goal, p.field, self.params, self.bounds,
                           path=p.traj.positions)
        self._last = (u, (time.perf_counter() - start) * 1e3)
        return u

    def act(self, p: Perception, u_nominal: np.ndarray, alpha: float | None) -> ControlStep:
        solve_ms = self._last[1] if self._last is not None else float("nan")
        self._omega_prev = float(u_nominal[1])
        return ControlStep(u=u_nominal, solve_ms=solve_ms)
