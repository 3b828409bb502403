"""The gap between the PyBullet Jackal and the ideal unicycle of eq:unicycle_dynamics.

    .venv/bin/python bench/model_gap.py

Measures, in an empty world: rise time (0 -> 90 %) of v under u = [a_max, 0] toward v_max and of omega
under u = [0, omega_max]; the turn-in-place rate (mean over 1-3 s); and the pose error after 5 s of the
command "hold v = 1 m/s, omega = 0.8 rad/s" (a = (1 - v) / dt, clipped) against the ideal unicycle fed the
same u sequence (integrated at 1 kHz). Prints a table, then ONE line of JSON.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.sim import JACKAL, LIDAR, SIM  # noqa: E402
from cbfsac_cli.geometry.world import WorldGeometry  # noqa: E402
from cbfsac_cli.sim.env import JackalSim  # noqa: E402

EMPTY = WorldGeometry(cylinders=np.zeros((0, 2)), cylinder_radius=0.075, cylinder_height=1.0,
                      walls=np.zeros((0, 2, 2)), wall_thickness=0.15, start=(0.0, 0.0, math.pi / 2),
                      goal=(0.0, 1000.0), bounds=(-10.0, -10.0, 10.0, 10.0))
DT = 1.0 / SIM.control_hz


def rise_time(times: list[float], values: list[float], target: float) -> float:
    """First time [s] the series reaches 90 % of target (nan if never)."""
    for t, v in zip(times, values, strict=True):
        if v >= 0.9 * target:
            return t
    return float("nan")


def ideal_unicycle(x0: tuple[float, float, float, float], inputs: list[tuple[float, float]]) -> np.ndarray:
    """eq:unicycle_dynamics integrated (1 kHz Euler) under piecewise-constant u per control cycle."""
    x, y, th, v = x0
    n = 100
    for a, w in inputs:
        for _ in range(n):
            x += v * math.cos(th) * DT / n
            y += v * math.sin(th) * DT / n
            th += w * DT / n
            v = min(max(v + a * DT / n, JACKAL.v_min), JACKAL.v_max)
    return np.array([x, y, th, v])


def main() -> None:
    with JackalSim(EMPTY, JACKAL, LIDAR, SIM) as sim:
        sim.reset(0)
        res = [sim.step(np.array([JACKAL.a_max, 0.0])) for _ in range(20)]
        t_v = rise_time([r.time for r in res], [r.state.v for r in res], JACKAL.v_max)
        v_peak = max(r.state.v for r in res)

        sim.reset(0)
        res = [sim.step(np.array([0.0, JACKAL.omega_max])) for _ in range(30)]
        t_w = rise_time([r.time for r in res], [r.state.omega for r in res], JACKAL.omega_max)
        turn = [r.state.omega for r in res if 1.0 <= r.time <= 3.0 + 1e-9]
        drift = math.hypot(res[-1].state.x, res[-1].state.y)

        sim.reset(0)
        inputs, state = [], sim.reset(0).state
        for _ in range(50):
            u = (min(max((1.0 - state.v) / DT, -JACKAL.a_max), JACKAL.a_max), 0.8)
            inputs.append(u)
            state = sim.step(np.array(u)).state
    ideal = ideal_unicycle((0.0, 0.0, math.pi / 2, 0.0), inputs)
    pos_err = math.hypot(state.x - ideal[0], state.y - ideal[1])
    yaw_err = math.remainder(state.theta - ideal[2], 2 * math.pi)

    figures = {
        "v_rise_90_s": round(t_v, 3),
        "v_peak_mps": round(v_peak, 3),
        "omega_rise_90_s": round(t_w, 3),
        "turn_in_place_mean_radps": round(float(np.mean(turn)), 3),
        "turn_in_place_ripple_pct": round(100 * float(np.ptp(turn)) / 2 / float(np.mean(turn)), 1),
        "turn_in_place_centre_drift_m": round(drift, 3),
        "arc_5s_position_error_m": round(pos_err, 3),
        "arc_5s_heading_error_rad": round(yaw_err, 3),
        "arc_5s_final_v_mps": round(state.v, 3),
    }
    for key, value in figures.items():
        print(f"{key:>30}: {value}")
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
