"""Which obstacle did each collision of a dynamic-family store touch: a mover or a static one?

    .venv/bin/python scripts/mover_contacts.py --db sqlite:////tmp/sweep.db [--set movers.speed_max=0.5 ...]

For every collision episode of worlds `dynamic:ID`, at the trace's last cycle (the true pose): the footprint's
distance to the movers, re-planned from the episode's seed exactly as the simulator drew them, against its
distance to the static obstacles; the nearer one is the one touched. Per eval run: mover contacts, static
contacts, mover contacts at rest (|v| < 0.1 m/s) and the median true speed at a mover contact. --set must repeat
the movers.* overrides the episodes ran with. Prints a table, then ONE line of JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from sqlalchemy import create_engine, text

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cbfsac_cli.config import load_config  # noqa: E402
from cbfsac_cli.geometry import barn  # noqa: E402
from cbfsac_cli.geometry.clearance import FootprintClearance, rectangle_to_circles  # noqa: E402
from cbfsac_cli.geometry.movers import mover_rng, plan_movers  # noqa: E402
from cbfsac_cli.runtime import params  # noqa: E402
from cbfsac_cli.store.episodes import load_trace  # noqa: E402
from cbfsac_cli.worldset import load_project_worlds  # noqa: E402

REST_SPEED = 0.1  # m/s


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--db", required=True, help="SQLAlchemy URL of the store")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="config override")
    args = parser.parse_args()
    cfg = load_config(overrides=args.set)
    movers = params.mover_params(cfg, cfg.movers.dynamic_count)
    worlds = {w.world_id: w for w in load_project_worlds()}
    engine = create_engine(args.db)
    with engine.connect() as c:
        rows = c.execute(text("select id, run_id, world_id, seed from episodes "
                              "where outcome = 'collision' and world_set = 'dynamic'")).all()
    runs: dict[int, dict] = {}
    for episode, run, world_id, seed in rows:
        geometry = barn.world_geometry(worlds[world_id].grid)
        trace = load_trace(engine, episode)
        field = plan_movers(geometry, movers, mover_rng(seed, f"dynamic:{world_id}"), cfg.episode.timeout_s)
        pose = (float(trace["x"][-1]), float(trace["y"][-1]), float(trace["theta"][-1]))
        static = FootprintClearance(cfg.robot.length, cfg.robot.width, geometry)(pose)
        mover = float(rectangle_to_circles(pose, cfg.robot.length, cfg.robot.width,
                                           field.positions(float(trace["t"][-1])), field.radius).min())
        r = runs.setdefault(run, {"mover": 0, "static": 0, "at_rest": 0, "speeds": []})
        if mover < static:
            r["mover"] += 1
            r["speeds"].append(abs(float(trace["v"][-1])))
            r["at_rest"] += abs(float(trace["v"][-1])) < REST_SPEED
        else:
            r["static"] += 1
    out = []
    print(f"{'run':>4} {'mover':>6} {'static':>7} {'at rest':>8} {'median v (m/s)':>15}")
    for run, r in sorted(runs.items()):
        median = round(float(np.median(r["speeds"])), 2) if r["speeds"] else None
        print(f"{run:>4} {r['mover']:>6} {r['static']:>7} {r['at_rest']:>8} {median!s:>15}")
        out.append({"run": run, "mover": r["mover"], "static": r["static"], "at_rest": r["at_rest"],
                    "median_speed_at_mover": median})
    print(json.dumps({"runs": out}))


if __name__ == "__main__":
    main()
