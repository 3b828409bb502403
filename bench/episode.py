"""Cost of one closed-loop control cycle in full episodes: PD + ZCBF (const), MPC + ZCBF (const), DWA.

    .venv/bin/python bench/episode.py [--worlds 3] [--repeat 1] [--controllers pd,mpc,dwa]

Runs each controller on the first `--worlds` worlds of the project's test split (seed 1, trial 0) through the
real EpisodeWorker (the same code path as `cbfsac eval`), `--repeat` times. Per episode: wall seconds, ms per
0.1 s control cycle (episode wall time / cycles, set-up included), the same in CPU time of this process (steadier
than wall time when other jobs share the cores), and a split by phase (wall) measured by timing wrappers
installed by this script only (they add ~2 us per call). Prints a table, then ONE line of JSON with
the medians over episodes per controller. Shared cores make timings noisy: compare runs made within minutes.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cbfsac_cli import worldset  # noqa: E402
from cbfsac_cli.config import load_config  # noqa: E402
from cbfsac_cli.control import trackers as controllers  # noqa: E402
from cbfsac_cli.dwa.controller import DWAController  # noqa: E402
from cbfsac_cli.geometry import clearance, esdf  # noqa: E402
from cbfsac_cli.runtime.episode import loop as episode  # noqa: E402
from cbfsac_cli.runtime.execution.pool import EpisodeWorker, Job, WorkerSetup  # noqa: E402
from cbfsac_cli.sim import env, lidar  # noqa: E402

#: Seconds spent per phase in the current episode (filled by the wrappers).
PHASES: dict[str, float] = defaultdict(float)
#: (controller, cbf) per bench row.
RUNS: dict[str, tuple[str, str]] = {"pd": ("pd", "const"), "mpc": ("mpc", "const"), "dwa": ("dwa", "none")}


def _timed(phase: str, fn: Callable) -> Callable:
    """fn wrapped so its wall time adds to PHASES[phase] [s]."""
    def wrapper(*args, **kwargs):  # noqa: ANN002, ANN003, ANN202
        start = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            PHASES[phase] += time.perf_counter() - start
    return wrapper


def _patch(owner: object, name: str, phase: str) -> None:
    setattr(owner, name, _timed(phase, getattr(owner, name)))


def _patch_first(phase: str, *targets: tuple[object, str, str]) -> None:
    """Time the first (module, attribute, method) that exists: the bench runs on older trees too (before/after)."""
    for module, attr, method in targets:
        owner = getattr(module, attr, None)
        if owner is not None:
            if method:
                _patch(owner, method, phase)
            else:
                _patch(module, attr, phase)
            return


def install_timers() -> None:
    """Phase timers: physics (substeps + contact checks), scan, clearance, map, esdf, planner, control."""
    _patch(env.JackalSim, "step", "sim_total")
    _patch(lidar.Lidar, "scan", "scan")
    _patch_first("clearance", (clearance, "FootprintClearance", "__call__"), (env, "footprint_clearance", ""))
    _patch(episode.OccupancyGrid, "update", "map")
    _patch_first("esdf", (esdf, "IncrementalEsdf", "update"), (esdf, "LocalEsdfCache", "__call__"),
                 (episode, "local_esdf", ""))
    _patch(episode.Planner, "update", "planner")
    _patch(episode, "progress", "progress")
    _patch(episode.EpisodeLoop, "perceive", "perceive_total")
    for cls in (controllers.PDController, controllers.MPCController, DWAController):
        _patch(cls, "nominal", "control")
        _patch(cls, "act", "control")


def run_one(worker: EpisodeWorker, world: object, controller: str, cbf: str) -> dict[str, object]:
    """One episode; returns its figures (ms per cycle by phase)."""
    PHASES.clear()
    cpu_start = time.process_time()
    result = worker.run(Job(world=world, controller=controller, cbf=cbf, trial=0, seed=1))
    cpu = time.process_time() - cpu_start
    meta = result.meta
    steps = max(int(meta["steps"]), 1)
    ph = {k: 1e3 * v / steps for k, v in PHASES.items()}
    physics = ph.get("sim_total", 0.0) - ph.get("scan", 0.0) - ph.get("clearance", 0.0)
    perceive_other = (ph.get("perceive_total", 0.0) - ph.get("map", 0.0) - ph.get("esdf", 0.0)
                      - ph.get("planner", 0.0))
    cycle = 1e3 * float(meta["wall_time"]) / steps
    split = {"physics": physics, "scan": ph.get("scan", 0.0), "clearance": ph.get("clearance", 0.0),
             "map": ph.get("map", 0.0), "esdf": ph.get("esdf", 0.0), "planner": ph.get("planner", 0.0),
             "perceive_other": perceive_other, "control": ph.get("control", 0.0),
             "progress": ph.get("progress", 0.0)}
    split["rest"] = cycle - sum(split.values())
    return {"world": world.world_id, "outcome": meta["outcome"], "steps": steps, "wall_s": float(meta["wall_time"]),
            "ms_per_cycle": cycle, "cpu_ms_per_cycle": 1e3 * cpu / steps, "phases": split, "sim_time": meta["sim_time"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worlds", type=int, default=3, help="first N worlds of the test split")
    ap.add_argument("--repeat", type=int, default=1, help="episodes per (controller, world)")
    ap.add_argument("--controllers", default="pd,mpc,dwa")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                    help="config override, as cbfsac --set (e.g. zcbf.form=braking to time the previous barrier)")
    args = ap.parse_args()
    install_timers()
    by_id = {w.world_id: w for w in worldset.load_project_worlds()}
    worlds = [by_id[i] for i in worldset.project_split()["test"][: args.worlds]]
    worker = EpisodeWorker(WorkerSetup.of(load_config(overrides=args.overrides)))
    summary: dict[str, dict[str, object]] = {}
    print(f"{'ctrl':5} {'world':>5} {'outcome':9} {'steps':>5} {'wall s':>7} {'ms/cyc':>7} {'cpu ms':>7}  "
          "phases (wall ms/cycle)")
    for name in args.controllers.split(","):
        controller, cbf = RUNS[name]
        rows = []
        for world in worlds:
            for _ in range(args.repeat):
                row = run_one(worker, world, controller, cbf)
                rows.append(row)
                phases = " ".join(f"{k}={v:.2f}" for k, v in row["phases"].items())
                print(f"{name:5} {row['world']:>5} {row['outcome']:9} {row['steps']:>5} {row['wall_s']:>7.2f} "
                      f"{row['ms_per_cycle']:>7.2f} {row['cpu_ms_per_cycle']:>7.2f}  {phases}", flush=True)
        keys = rows[0]["phases"].keys()
        summary[name] = {
            "ms_per_cycle": statistics.median(r["ms_per_cycle"] for r in rows),
            "cpu_ms_per_cycle": statistics.median(r["cpu_ms_per_cycle"] for r in rows),
            "wall_s_per_episode": statistics.median(r["wall_s"] for r in rows),
            "phases_ms": {k: round(statistics.median(r["phases"][k] for r in rows), 3) for k in keys},
            "episodes": [{"world": r["world"], "outcome": r["outcome"], "steps": r["steps"],
                          "sim_time": r["sim_time"], "wall_s": round(r["wall_s"], 3)} for r in rows],
        }
    print(json.dumps({"bench": "episode", "worlds": [w.world_id for w in worlds], "repeat": args.repeat,
                      "results": summary}))


if __name__ == "__main__":
    main()
