"""Eval throughput on local worker processes vs Ray on this machine: episodes per second and Ray's overhead.

Runs the same `cbfsac eval` (PD, constant alpha, `--episodes` of the project's worlds, default config) with
`--executor local --workers N` and `--executor ray --workers N` (a private Ray instance of N CPUs, started
and stopped by the command), alternately, `--repeats` times each, each into a new SQLite store. Per run:
the command's wall time, and the steady-state rate from the episodes' commit times (episodes 2..n over the
time between the first and last commit), which leaves out start-up (imports, the fork server, ray.init,
the workers' first imports). Overhead per episode: what a worker slot spends per episode beyond the episode
itself, (N / steady-state rate - mean in-worker episode wall) / mean in-worker episode wall, per executor:
dispatch, result transfer, recording. Wall-clock rates alone mislead on a shared machine: Ray's workers each
start a session of their own, and with the kernel's autogroup scheduling each session gets an equal CPU share
against the other load, while the local pool's workers share the command's one (measured here: 2.1 s per
episode in a Ray worker, 3.5 s in a local one, for the same episodes). The machine is shared: medians of the
repeats are reported. Ends with one JSON line.

    .venv/bin/python bench/executor.py                   # 16 episodes x 2 repeats x 2 executors, ~4-6 min
    .venv/bin/python bench/executor.py --episodes 8 --repeats 1
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cbfsac_cli.store import episodes_frame, make_engine  # noqa: E402


def run_eval(executor: str, workers: int, episodes: int) -> dict[str, float]:
    """One eval command; its wall time and steady-state episodes per second."""
    with tempfile.TemporaryDirectory(prefix="cbfsac-bench-") as tmp:
        url = f"sqlite:///{Path(tmp) / 'bench.db'}"
        cmd = [sys.executable, "-m", "cbfsac_cli", "--db", url, "eval", "--controller", "pd", "--cbf", "const",
               "--worlds", f"own:0-{episodes - 1}", "--workers", str(workers), "--executor", executor, "--json"]
        env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}  # Ray: a private instance
        start = time.perf_counter()
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
        wall = time.perf_counter() - start
        frame = episodes_frame(make_engine(url))
    commits = sorted(frame["created_at"])
    span = (commits[-1] - commits[0]).total_seconds()
    return {"wall_s": wall, "steady_eps_per_s": (len(commits) - 1) / span, "episodes": len(commits),
            "mean_episode_wall_s": float(frame["wall_time"].mean())}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=16)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    runs: dict[str, list[dict[str, float]]] = {"local": [], "ray": []}
    for _ in range(args.repeats):
        for executor in ("local", "ray"):
            result = run_eval(executor, args.workers, args.episodes)
            runs[executor].append(result)
            print(f"{executor}: {result['episodes']} episodes in {result['wall_s']:.1f} s (whole command), "
                  f"steady state {result['steady_eps_per_s']:.3f} episodes/s, "
                  f"{result['mean_episode_wall_s']:.2f} s per episode in its worker")
    figures: dict[str, float] = {"episodes": args.episodes, "workers": args.workers, "repeats": args.repeats}
    for executor, results in runs.items():
        for key in ("wall_s", "steady_eps_per_s", "mean_episode_wall_s"):
            figures[f"{executor}_{key}"] = round(statistics.median(r[key] for r in results), 3)
        figures[f"{executor}_command_eps_per_s"] = round(args.episodes / figures[f"{executor}_wall_s"], 3)
    for executor in runs:
        slot = args.workers / figures[f"{executor}_steady_eps_per_s"]  # a worker slot's seconds per episode
        episode = figures[f"{executor}_mean_episode_wall_s"]
        figures[f"{executor}_overhead_per_episode_s"] = round(slot - episode, 3)
        figures[f"{executor}_overhead_per_episode_pct"] = round(100 * (slot - episode) / episode, 1)
        startup = figures[f"{executor}_wall_s"] - args.episodes / figures[f"{executor}_steady_eps_per_s"]
        figures[f"{executor}_startup_s"] = round(startup, 1)
        print(f"{executor}: overhead {figures[f'{executor}_overhead_per_episode_s']} s per episode "
              f"({figures[f'{executor}_overhead_per_episode_pct']} % of the episode), start-up ~{startup:.1f} s")
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
