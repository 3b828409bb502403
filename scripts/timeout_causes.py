"""Why episodes time out: each timeout of an eval run classified from its stored trace (its last --window seconds).

    .venv/bin/python scripts/timeout_causes.py --db sqlite:///cbfsac.db RUN [RUN ...] [--window 20]

  moving:  the robot still drove (|v| > 0.1 m/s at some cycle): too slow, or going round in circles;
  wedged:  at rest, the tracker asking to move (mean positive a_Lambda > 0.5 m/s^2 or mean |omega_Lambda| > 0.3
           rad/s) and the barrier holding it: where every motion lowers h, or where the deadlock manoeuvre
           (`[unstick]`) found none;
  stalled: at rest and the tracker itself asks for next to nothing: the MPC's own rows hold its plan at a crawl
           (a small alpha), the paper's "caution would deadlock".
Prints one line per run (RUN: an eval run id, as `cbfsac report` lists them), then ONE line of JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from pathlib import Path

import numpy as np
from sqlalchemy import create_engine, select

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cbfsac_cli.modes import Outcome  # noqa: E402
from cbfsac_cli.store.episodes import load_trace  # noqa: E402
from cbfsac_cli.store.models import Episode  # noqa: E402

MOVING_SPEED = 0.1  # m/s
ASKS_ACCEL = 0.5  # m/s^2
ASKS_TURN = 0.3  # rad/s
KINDS = ("moving", "wedged", "stalled")


def classify(trace: dict[str, np.ndarray], window: float) -> str:
    """moving, wedged or stalled, from the trace's last `window` seconds."""
    tail = trace["t"] > trace["t"][-1] - window
    if np.abs(trace["v"][tail]).max() > MOVING_SPEED:
        return "moving"
    asks = (np.mean(np.maximum(trace["a_nom"][tail], 0.0)) > ASKS_ACCEL
            or np.mean(np.abs(trace["omega_nom"][tail])) > ASKS_TURN)
    return "wedged" if asks else "stalled"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("runs", type=int, nargs="+", help="eval run ids")
    ap.add_argument("--db", default="sqlite:///cbfsac.db", help="SQLAlchemy URL of the store")
    ap.add_argument("--window", type=float, default=20.0, help="seconds before the timeout read [s]")
    args = ap.parse_args()
    engine = create_engine(args.db)
    figures = {}
    for run in args.runs:
        with engine.connect() as conn:
            rows = conn.execute(select(Episode.id, Episode.outcome).where(Episode.run_id == run)).all()
        if not rows:
            sys.exit(f"error: run {run} has no episodes in {args.db}")
        kinds = Counter(classify(load_trace(engine, eid), args.window) for eid, outcome in rows
                        if outcome == Outcome.timeout)
        n = len(rows)
        figures[run] = {"episodes": n, **{k: kinds.get(k, 0) for k in KINDS}}
        print(f"run {run}: {n} episodes, {sum(kinds.values())} timeouts: "
              + ", ".join(f"{k} {kinds.get(k, 0)} ({kinds.get(k, 0) / n:.3f})" for k in KINDS))
    print(json.dumps({"timeout_causes": figures}))


if __name__ == "__main__":
    main()
