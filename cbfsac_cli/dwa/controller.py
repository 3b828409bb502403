"""The DWA baseline as a Controller for the episode loop: move_base + navfn + base_local_planner's DWA on the
sensed map (dwa.move_base), the row of Table I with no ZCBF. It plans its own global path; the loop's
receding-horizon reference is not used."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from cbfsac_cli.control.interface import ControlStep, Perception
from cbfsac_cli.dwa.local_planner import DWAParams
from cbfsac_cli.dwa.move_base import MoveBase, MoveBaseParams
from cbfsac_cli.modes import ControllerName


@dataclass(frozen=True)
class DWASetup:
    """move_base's and the local planner's parameters, the DWA's control period dt [s] and the robot's limits
    a_max [m/s^2], omega_max [rad/s] that its velocity commands are turned into inputs within."""

    move_base: MoveBaseParams
    dwa: DWAParams
    dt: float
    a_max: float
    omega_max: float


class DWAController:
    """Velocity commands (vx, vtheta) of move_base turned into u = [a, omega] for one control period."""

    name = ControllerName.dwa.value

    def __init__(self, setup: DWASetup) -> None:
        self.move_base = MoveBase(setup.move_base, setup.dwa)
        self.dt, self.a_max, self.omega_max = setup.dt, setup.a_max, setup.omega_max
        self._vtheta = 0.0  # the last commanded turn rate: the drive reaches it within ~0.07 s (odometry's)
        self._last: tuple[np.ndarray, float] | None = None

    def reset(self) -> None:
        self.move_base.reset()
        self._vtheta = 0.0
        self._last = None

    def nominal(self, p: Perception) -> np.ndarray:
        if p.sensed is None:
            raise ValueError("the DWA needs the sensed map (Perception.sensed)")
        start = time.perf_counter()
        v = float(p.x[3])
        cmd = self.move_base.step(p.x[:3], np.array([v, self._vtheta]), p.sensed, p.goal, p.t)
        a = float(np.clip((cmd.vx - v) / self.dt, -self.a_max, self.a_max))
        u = np.array([a, float(np.clip(cmd.vtheta, -self.omega_max, self.omega_max))])
        self._last = (u, (time.perf_counter() - start) * 1e3)
        return u

    def act(self, p: Perception, u_nominal: np.ndarray, alpha: float | None) -> ControlStep:
        solve_ms = self._last[1] if self._last is not None else float("nan")
        self._vtheta = float(u_nominal[1])
        return ControlStep(u=u_nominal, solve_ms=solve_ms)

    def diagnostics(self) -> dict[str, object]:
        """Counts of the episode: cycles per command kind, recoveries, global-plan failures, aborted."""
        c = self.move_base.counters
        return {"dwa_kinds": dict(c.kinds), "dwa_recoveries": c.recoveries, "dwa_plan_failures": c.plan_failures,
                "dwa_aborted": c.aborted}
