"""How much could choosing alpha win? Per-episode agreement and the "oracle" of a group of constant-alpha runs.

    .venv/bin/python scripts/alpha_oracle.py --db sqlite:///sweep.db 1,2,5,8,9 3,4,5,6,7

Each group is eval runs (a `cbfsac sweep`'s, one per alpha) on the same (world, trial) pairs and seeds. Per group:
each run's success; for each pair of runs how many episodes only one of them solves and how many both fail; the
oracle, the share of (world, trial) pairs that at least one run of the group solves (an upper bound on picking
alpha per episode, 95% Wilson interval), and the same picking one run per world. Compare a group of alphas far
apart with one of alphas close together: where both oracles are alike, what the oracle gains over the best run is a
redraw of a chaotic outcome, not a better alpha. Prints a few lines per group, then ONE line of JSON.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import sys
from pathlib import Path

from sqlalchemy import create_engine, select

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from cbfsac_cli.modes import Outcome  # noqa: E402
from cbfsac_cli.store.models import Episode  # noqa: E402

Key = tuple[str, int, int]


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95% Wilson interval of k successes in n."""
    p = k / n
    d = 1 + z * z / n
    m = p + z * z / (2 * n)
    r = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return (m - r) / d, (m + r) / d


def solved(engine, run: int) -> dict[Key, bool]:  # noqa: ANN001 - an Engine
    """(world_set, world_id, trial) -> whether the episode of `run` succeeded."""
    query = select(Episode.world_set, Episode.world_id, Episode.trial, Episode.outcome).where(Episode.run_id == run)
    with engine.connect() as conn:
        rows = conn.execute(query).all()
    if not rows:
        sys.exit(f"error: run {run} has no episodes")
    return {(s, w, t): o == Outcome.success for s, w, t, o in rows}


def group_figures(outcomes: dict[int, dict[Key, bool]]) -> dict[str, object]:
    runs = list(outcomes)
    keys = sorted(set.intersection(*(set(o) for o in outcomes.values())))
    if not keys:
        sys.exit(f"error: runs {runs} share no (world, trial) pairs")
    n = len(keys)
    success = {r: sum(outcomes[r][k] for k in keys) / n for r in runs}
    pairs = {f"{a}-{b}": {"only_first": sum(outcomes[a][k] and not outcomes[b][k] for k in keys),
                          "only_second": sum(outcomes[b][k] and not outcomes[a][k] for k in keys),
                          "both_fail": sum(not outcomes[a][k] and not outcomes[b][k] for k in keys)}
             for a, b in itertools.combinations(runs, 2)}
    any_ok = sum(any(outcomes[r][k] for r in runs) for k in keys)
    worlds = sorted({k[:2] for k in keys})
    per_world = sum(max(sum(outcomes[r][k] for k in keys if k[:2] == w) for r in runs) for w in worlds)
    lo, hi = wilson(any_ok, n)
    return {"runs": runs, "episodes": n, "success": success, "best": max(success.values()), "pairs": pairs,
            "oracle": any_ok / n, "oracle_ci": [lo, hi], "oracle_per_world": per_world / n}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("groups", nargs="+", help="comma-separated eval run ids, one group per argument")
    ap.add_argument("--db", default="sqlite:///cbfsac.db", help="SQLAlchemy URL of the store")
    args = ap.parse_args()
    engine = create_engine(args.db)
    figures = []
    for group in args.groups:
        runs = [int(r) for r in group.split(",")]
        g = group_figures({r: solved(engine, r) for r in runs})
        figures.append(g)
        print(f"runs {runs}: {g['episodes']} episodes each; success "
              + " ".join(f"{g['success'][r]:.3f}" for r in runs)
              + f"; oracle {g['oracle']:.3f} [{g['oracle_ci'][0]:.2f}, {g['oracle_ci'][1]:.2f}],"
              f" per world {g['oracle_per_world']:.3f}")
        for pair, c in g["pairs"].items():
            print(f"  {pair}: only the first solves {c['only_first']}, only the second {c['only_second']},"
                  f" both fail {c['both_fail']}")
    print(json.dumps({"alpha_oracle": figures}))


if __name__ == "__main__":
    main()
