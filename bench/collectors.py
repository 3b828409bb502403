"""Many collectors, one learner on one PostgreSQL store: transitions per second with 1, 2 and 4 collectors.

For each count, on a new database of a throwaway PostgreSQL server (devtools.local_services, 127.0.0.1):
a `cbfsac train --watch` and that many `cbfsac collect --updates-per-episode 0 --policy latest` processes,
each `--episodes` PD episodes on its own train worlds (default config, but small networks so the watcher's
rounds stay short). Reported per count: transitions stored, the rate from the first to the last episode's
commit (steady state: leaves out each process's start-up), the rate over the whole wall time, the versions
the watcher published and how many of them the collectors acted with, and a check that the store holds
exactly the transitions the collectors reported. On this 2-core machine the simulation is CPU-bound, so
more than two collectors cannot add throughput; the figure shows what sharing one store costs. Ends with
one JSON line.

    .venv/bin/python bench/collectors.py                 # 1, 2, 4 collectors x 6 episodes, ~4-6 min
    .venv/bin/python bench/collectors.py --episodes 2 --counts 1,2
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sqlalchemy import func, select  # noqa: E402

from cbfsac_cli.store import make_engine, open_store  # noqa: E402
from cbfsac_cli.store.models import Episode, Policy, Run, Transition  # noqa: E402
from cbfsac_cli.worldset import project_split  # noqa: E402
from devtools.local_services import postgres, postgres_unavailable  # noqa: E402

SMALL = ["--set", "sac.batch_size=64", "--set", "sac.hidden=[64, 64]"]


def _cli(url: str, *args: str) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "cbfsac_cli", "--db", url, *SMALL, *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"},
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


def run_count(url: str, collectors: int, episodes: int) -> dict[str, float]:
    """One store, one watcher, `collectors` collectors; the figures of that count."""
    engine = open_store(url, create=True)
    watcher = _cli(url, "train", "--controller", "pd", "--watch", "--every", "200", "--updates", "20", "--poll", "0.5")
    while True:
        with engine.connect() as conn:
            if conn.execute(select(func.count()).select_from(Run).where(Run.kind == "train")).scalar_one():
                break
        time.sleep(0.2)
    train = project_split()["train"]
    start = time.perf_counter()
    procs = [_cli(url, "collect", "--controller", "pd", "--worlds",
                  "own:" + ",".join(str(w) for w in train[k * episodes:(k + 1) * episodes]),
                  "--episodes-per-world", "1", "--updates-per-episode", "0", "--policy", "latest", "--seed", str(k))
             for k in range(collectors)]
    outputs = [p.communicate(timeout=1800) for p in procs]
    wall = time.perf_counter() - start
    watcher.send_signal(signal.SIGINT)
    watcher.communicate(timeout=300)
    if any(p.returncode for p in procs):
        raise RuntimeError(f"a collector failed: {[err[-500:] for _, err in outputs]}")
    reported = sum(int(re.search(r"(\d+) transitions", " ".join(out.split())).group(1)) for out, _ in outputs)
    with make_engine(url).connect() as conn:
        rows = conn.execute(select(func.count()).select_from(Transition)).scalar_one()
        commits = sorted(t for (t,) in conn.execute(select(Episode.created_at)))
        first_steps = conn.execute(select(func.sum(Episode.n_transitions)).where(
            Episode.created_at == commits[0])).scalar_one()
        acted = {v for (v,) in conn.execute(select(Episode.policy_version)) if v is not None}
        versions = conn.execute(select(func.count()).select_from(Policy)).scalar_one()
    span = (commits[-1] - commits[0]).total_seconds()
    return {"transitions": rows, "exact": rows == reported, "wall_s": round(wall, 1),
            "steady_transitions_per_s": round((rows - first_steps) / span, 1) if span > 0 else None,
            "wall_transitions_per_s": round(rows / wall, 1), "versions_published": versions,
            "versions_acted_with": len(acted)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=6, help="episodes per collector")
    parser.add_argument("--counts", default="1,2,4", help="collector counts to run")
    args = parser.parse_args()
    reason = postgres_unavailable()
    if reason is not None:
        print(f"skipped: {reason}")
        print(json.dumps({"skipped": reason}))
        return
    figures: dict[str, object] = {"episodes_per_collector": args.episodes}
    with postgres() as server:
        for count in (int(c) for c in args.counts.split(",")):
            result = run_count(server.create_database(f"bench_{count}"), count, args.episodes)
            print(f"{count} collector(s): {result['transitions']} transitions (exact: {result['exact']}), "
                  f"{result['steady_transitions_per_s']} transitions/s between the first and last commit, "
                  f"{result['wall_transitions_per_s']}/s over {result['wall_s']} s; watcher published "
                  f"{result['versions_published']} versions, collectors acted with {result['versions_acted_with']}")
            figures |= {f"c{count}_{key}": value for key, value in result.items()}
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
