"""Where a control cycle's and a SAC update's time goes, measured by a sampling profiler (pyinstrument) on real
episodes and real updates: each component's share of the time, exclusive (a frame's time goes to the nearest
component above it; "other" is the rest: the loop's own Python and numpy calls outside them).

    .venv/bin/pip install pyinstrument      # a profiler, not a dependency of cbfsac
    .venv/bin/python scripts/profile_shares.py [--controllers pd:const,mpc:const,dwa:none] [--worlds 2,14,25]

Episodes: the shipped config (the realism profile), one warm-up episode, then one episode per world; the
SAC update: batch 512, one torch thread, 200 updates after 20 of warm-up. Under the profiler a cycle runs
~10-20 % slower than in bench/episode.py. Prints a table per part, then ONE line of JSON.
"""

from __future__ import annotations

import argparse
import collections
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))

#: (label, function names, file the function is in, or None for any): the components of a control cycle.
CYCLE = [
    ("sim: physics + contacts", {"step"}, "sim/env.py"),
    ("sim: LiDAR scan", {"scan"}, "sim/lidar.py"),
    ("sim: true clearance (metrics)", {"_clearance", "rectangle_to_circles"}, "sim/env.py"),
    ("map update", {"update"}, "geometry/occupancy.py"),
    ("ESDF update", {"update"}, "geometry/esdf.py"),
    ("planner", {"update"}, "planning/planner.py"),
    ("MPC: QP build + field samples", {"_qp_data", "_barrier_rows", "first_qp"}, "control/mpc.py"),
    ("MPC: QP solve (Clarabel)", {"solve"}, "control/mpc_qp.py"),
    ("one-step certificate", {"certify"}, "control/one_step.py"),
    ("PD filter + recovery", {"certify_closed_form", "recovery_input"}, None),
    ("deadlock manoeuvres", {"_way_out", "_manoeuvre_step"}, "control/trackers.py"),
    ("DWA: costmaps", {"_costmap"}, "dwa/move_base.py"),
    ("DWA: global plan (navfn)", {"_global_plan"}, "dwa/move_base.py"),
    ("DWA: local planner (rollouts, scoring)", {"_local_plan"}, "dwa/move_base.py"),
    ("perception: h, Lie derivatives, s_t", {"perceive", "observe"}, "runtime/episode/loop.py"),
    ("reward + records", {"reward", "record", "finish"}, "runtime/episode/loop.py"),
]
#: The parts of one SAC update (the outermost counts: the target critics inside the TD target are its own).
UPDATE = [
    ("TD target: actor sample + target critics at s'", {"td_target"}, None),
    ("backward passes (critics, then actor)", {"backward"}, None),
    ("optimiser steps (Adam)", {"step"}, None),
    ("target update (Polyak)", {"polyak_update"}, None),
    ("batch to tensors, normaliser", {"_as_tensors"}, None),
    ("actor sample at s (policy loss)", {"sample"}, None),
    ("critics forward (Q at s, a and at s, a_pi)", {"forward"}, None),
    ("zero_grad", {"zero_grad"}, None),
]
OTHER = "other"


def _label(frame, groups) -> str | None:  # noqa: ANN001 - a pyinstrument Frame
    path = frame.file_path_short or ""
    for label, names, where in groups:
        if frame.function in names and (where is None or path.endswith(where)):
            return label
    return None


def shares(root, groups, innermost: bool) -> dict[str, float]:  # noqa: ANN001
    """Each label's exclusive time as % of the root's: the nearest labelled frame above (innermost) or the
    outermost one."""
    out: collections.Counter[str] = collections.Counter()

    def walk(frame, current: str) -> None:  # noqa: ANN001
        own = _label(frame, groups)
        label = (own or current) if innermost or current == OTHER else current
        out[label] += frame.time - sum(child.time for child in frame.children)
        for child in frame.children:
            walk(child, label)

    walk(root, OTHER)
    return {label: round(100.0 * t / root.time, 1) for label, t in out.most_common()}


def profile_cycles(controllers: list[tuple[str, str]], world_ids: list[int]) -> dict[str, object]:
    from pyinstrument import Profiler

    from cbfsac_cli import worldset
    from cbfsac_cli.config import load_config
    from cbfsac_cli.runtime.execution.pool import EpisodeWorker, Job, WorkerSetup

    cfg = load_config()
    worlds = [w for w in worldset.load_project_worlds() if w.world_id in world_ids]
    figures: dict[str, object] = {}
    for ctrl, cbf in controllers:
        worker = EpisodeWorker(WorkerSetup.of(cfg))
        worker.run(Job(world=worlds[0], controller=ctrl, cbf=cbf, trial=0, seed=1))  # warm: imports, compiles
        profiler, cycles = Profiler(interval=0.0005), 0
        profiler.start()
        for world in worlds:
            cycles += int(worker.run(Job(world=world, controller=ctrl, cbf=cbf, trial=0, seed=world.world_id))
                          .meta["steps"])
        profiler.stop()
        worker.close()
        root = profiler.last_session.root_frame()
        figures[ctrl] = {"ms_per_cycle": round(1e3 * root.time / cycles, 2), "cycles": cycles,
                         "shares_pct": shares(root, CYCLE, innermost=True)}
    return figures


def profile_update(updates: int = 200) -> dict[str, object]:
    import numpy as np
    import torch
    from pyinstrument import Profiler
    from sac import BOUNDS, NORM, PARAMS, as_float32, random_batch

    from cbfsac_cli.rl.sac import SACAgent

    torch.set_num_threads(1)
    agent = SACAgent(9, 1, PARAMS, seed=0, normalisation=NORM, alpha_bounds=BOUNDS)
    batch = as_float32(random_batch(np.random.default_rng(0), 512))
    for _ in range(20):
        agent.update(batch)
    profiler = Profiler(interval=0.0002)
    profiler.start()
    for _ in range(updates):
        agent.update(batch)
    profiler.stop()
    root = profiler.last_session.root_frame()
    return {"ms_per_update": round(1e3 * root.time / updates, 2), "shares_pct": shares(root, UPDATE, innermost=False)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--controllers", default="pd:const,mpc:const,dwa:none")
    parser.add_argument("--worlds", default="2,14,25")
    args = parser.parse_args()
    try:
        import pyinstrument  # noqa: F401
    except ModuleNotFoundError:
        raise SystemExit("needs the pyinstrument profiler: .venv/bin/pip install pyinstrument") from None
    controllers = [tuple(c.split(":")) for c in args.controllers.split(",")]
    figures = {"cycle": profile_cycles(controllers, [int(w) for w in args.worlds.split(",")]),  # type: ignore[arg-type]
               "sac_update_b512_t1": profile_update()}
    for part, rows in [*figures["cycle"].items(), ("sac update (b512, 1 thread)", figures["sac_update_b512_t1"])]:
        print(f"== {part}: " + ", ".join(f"{k} {v}" for k, v in rows.items() if k != "shares_pct"))
        for label, pct in rows["shares_pct"].items():
            print(f"   {pct:5.1f} %  {label}")
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
