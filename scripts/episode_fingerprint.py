"""Fingerprints of the episodes in a store: one SHA-256 per episode over its trace and its stored figures.

Two checkouts that give the same fingerprints for the same eval command ran bit-identical episodes: use it
before and after a restructuring that must not change behaviour.

    cbfsac --db sqlite:////tmp/fp.db eval --controller mpc --cbf none,const,schedule --worlds own:0-2
    cbfsac --db sqlite:////tmp/fp.db eval --controller pd --cbf none,const,schedule --worlds own:0-2
    .venv/bin/python scripts/episode_fingerprint.py --db sqlite:////tmp/fp.db > before.json
    (restructure, rerun the same commands into a new store)
    .venv/bin/python scripts/episode_fingerprint.py --db sqlite:////tmp/fp2.db --against before.json

Timings (solve_ms, wall_time, the solver's timing percentiles) and ids are left out: they differ between runs
of the same code. Prints one line per episode, then ONE line of JSON (with --against: how many differ).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

import numpy as np
from sqlalchemy import create_engine, select

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from cbfsac_cli.store.episodes import load_trace  # noqa: E402
from cbfsac_cli.store.models import Episode  # noqa: E402

#: Columns that hold timings or identities, not behaviour.
_TIMING = {"id", "run_id", "created_at", "wall_time", "solve_ms_median", "solve_ms_p99", "solve_ms_max"}
_TRACE_TIMING = {"solve_ms"}


def fingerprint(row: dict[str, object], trace: dict[str, np.ndarray]) -> str:
    """SHA-256 over the episode's behaviour: its stored figures (timings left out) and every trace array."""
    digest = hashlib.sha256()
    figures = {k: v for k, v in row.items() if k not in _TIMING}
    digest.update(json.dumps(figures, sort_keys=True, default=str).encode())
    for key in sorted(set(trace) - _TRACE_TIMING):
        array = np.ascontiguousarray(trace[key])
        digest.update(key.encode() + str(array.dtype).encode() + array.tobytes())
    return digest.hexdigest()


def episode_label(row: dict[str, object]) -> str:
    """run, controller, mode, world, trial and constant alpha: an episode's identity in two stores filled by the
    same commands in the same order."""
    alpha = row["extra"].get("alpha") if isinstance(row["extra"], dict) else None
    return (f"run {row['run_id']}/{row['controller']}/{row['cbf_mode']}/{row['world_set']}:{row['world_id']}"
            f"/trial {row['trial']}/alpha {alpha}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--db", required=True, help="SQLAlchemy URL of the store")
    ap.add_argument("--against", type=Path, help="a previous output of this script to compare with")
    args = ap.parse_args()
    engine = create_engine(args.db)
    with engine.connect() as conn:
        rows = [dict(r._mapping) for r in conn.execute(select(Episode.__table__).order_by(Episode.id))]
    if not rows:
        sys.exit(f"error: no episodes in {args.db}")
    prints: dict[str, str] = {}
    for row in rows:
        extra = dict(row["extra"] or {})
        extra.pop("wall_time", None)
        row["extra"] = extra
        label = episode_label(row)
        prints[label] = fingerprint(row, load_trace(engine, int(row["id"])))
        print(f"{prints[label][:16]}  {row['outcome']:9s} {label}")
    result: dict[str, object] = {"episodes": len(prints), "fingerprints": prints}
    if args.against is not None:
        before = json.loads(args.against.read_text().strip().splitlines()[-1])["fingerprints"]
        differ = sorted(k for k in before.keys() | prints.keys() if before.get(k) != prints.get(k))
        for label in differ:
            print(f"differs: {label}")
        result.update({"compared": len(before.keys() | prints.keys()), "differ": len(differ)})
    print(json.dumps(result))


if __name__ == "__main__":
    main()
