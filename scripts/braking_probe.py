"""What deceleration does the drawn robot deliver? The barrier's zcbf.a_brake must not exceed it.

    .venv/bin/python scripts/braking_probe.py [--latency 0.1]

In an empty world, for the nominal robot and the corners of the model spread's ranges (configs/default.toml
[spread]: payload, floor friction, torque scale), drive straight at v0 (1, 1.5, 2 m/s), then command full
braking u = [-a_max, 0] through the drive (robot.latency_s later, as the episodes do) and measure the true
stopping distance from the cycle the command was given; the effective deceleration is v0^2 / (2 (d - v0 L)).
Prints a table, then ONE line of JSON with the least effective deceleration over the corners.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.model_gap import EMPTY  # noqa: E402
from bench.sim import JACKAL, LIDAR, SIM  # noqa: E402
from cbfsac_cli.config import load_config  # noqa: E402
from cbfsac_cli.sim.env import IDEAL, JackalSim, ModelSpread  # noqa: E402

SPEEDS = (1.0, 1.5, 2.0)  # m/s


def stopping_distance(sim: JackalSim, v0: float, seed: int) -> float:
    """True distance [m] from the cycle full braking is commanded at v0 [m/s] to rest."""
    res = sim.reset(seed)
    dt = 1.0 / SIM.control_hz
    for _ in range(200):  # reach v0 (true speed)
        res = sim.step([min(max((v0 - res.sensed.estimate.v) / dt, -3.0), 3.0), 0.0])
        if abs(res.state.v - v0) < 0.01 and sim.time > 2.0:
            break
    x0, y0 = res.state.x, res.state.y
    for _ in range(100):
        res = sim.step([-JACKAL.a_max, 0.0])
        if res.state.v < 0.01:
            break
    return math.hypot(res.state.x - x0, res.state.y - y0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--latency", type=float, default=None, help="robot.latency_s [s] (default: the config's)")
    args = parser.parse_args()
    cfg = load_config()
    latency = cfg.robot.latency_s if args.latency is None else args.latency
    s = cfg.spread
    rows, least = [], math.inf
    for payload, friction, torque in itertools.product(s.payload_kg, s.friction, s.torque_scale):
        spread = ModelSpread((payload, payload), (friction, friction), (torque, torque))
        sim = JackalSim(EMPTY, JACKAL, LIDAR, SIM, dataclasses.replace(IDEAL, latency_s=latency, spread=spread))
        for v0 in SPEEDS:
            d = stopping_distance(sim, v0, 0)
            a_eff = v0 ** 2 / (2.0 * max(d - v0 * latency, 1e-6))
            least = min(least, a_eff)
            rows.append({"payload_kg": payload, "friction": friction, "torque_scale": torque, "v0": v0,
                         "stop_m": round(d, 3), "a_eff": round(a_eff, 2)})
            print(f"payload {payload:5.1f} kg  friction {friction:.2f}  torque x{torque:.2f}  v0 {v0:.1f} m/s: "
                  f"stops in {d:.3f} m, effective {a_eff:.2f} m/s^2")
        sim.close()
    print(json.dumps({"latency_s": latency, "least_deceleration": round(least, 2), "rows": rows}))


if __name__ == "__main__":
    main()
