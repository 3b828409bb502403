"""Why episodes collide: each collision classified, from its trace, by the causes the paper names (section IV).

    .venv/bin/python scripts/collision_causes.py [--controller mpc] [--cbf none] [--alpha A] [--worlds test]
                                                 [--trial 0] [--set key=value ...]

Runs the episodes in this process through the real EpisodeWorker (the code path of `cbfsac eval`), recording
every reference r(t; t0) the planner hands the controller, and for each collision looks at its last
--window seconds:
  reference_close: the reference in force passes within 5 cm of contact in the next second (the true footprint
                   at r(tau), tau in [t, t + 1 s], heading along the path, against the true obstacles): it "cuts
                   too close to obstacles", or runs into one it was planned before seeing;
  tracking_error:  the robot was more than 0.15 m from the reference point it was tracking, or its heading more
                   than 0.25 rad off the path's (the 0.51 m body then sweeps ~6 cm beyond the reference's footprint);
  newly_sensed:    the sensed d_o fell by more than motion explains in one cycle (by 0.1 m more than v dt): an
                   obstacle appeared in the map close ahead, making the reference stale.
A collision can have several causes. Prints one line per collision, a summary, then ONE line of JSON.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cbfsac_cli import worldset  # noqa: E402
from cbfsac_cli.config import load_config  # noqa: E402
from cbfsac_cli.geometry import barn  # noqa: E402
from cbfsac_cli.geometry.clearance import FootprintClearance  # noqa: E402
from cbfsac_cli.modes import CbfMode, ControllerName, Outcome  # noqa: E402
from cbfsac_cli.planning.planner import Planner  # noqa: E402
from cbfsac_cli.runtime.episode import loop as episode_mod  # noqa: E402
from cbfsac_cli.runtime.execution.pool import EpisodeWorker, Job, WorkerSetup, episode_seed  # noqa: E402

REFERENCE_CONTACT_M = 0.05
TRACKING_ERROR_M = 0.15
HEADING_ERROR_RAD = 0.25
SENSING_JUMP_M = 0.1


class RecordingPlanner(Planner):
    """The planner, keeping (t, trajectory) of every cycle."""

    log: list[tuple[float, object]] = []

    def update(self, state, grid, t):  # noqa: ANN001, ANN201 - Planner.update
        traj = super().update(state, grid, t)
        RecordingPlanner.log.append((t, traj))
        return traj


def _pose(traj, t: float) -> tuple[float, float, float]:  # noqa: ANN001 - a Trajectory
    """(x, y, heading along the path) of the reference at t [s]."""
    point, ahead = traj.position(t), traj.position(min(t + 0.05, traj.t_final))
    if np.linalg.norm(ahead - point) < 1e-6:  # at rest at the end: the heading of the last stretch
        point, ahead = traj.position(max(t - 0.05, traj.t0)), point
    return float(point[0]), float(point[1]), math.atan2(ahead[1] - point[1], ahead[0] - point[0])


def causes(trace: dict[str, np.ndarray], log: list[tuple[float, object]], footprint: FootprintClearance,
           window: float, dt: float) -> tuple[list[str], dict[str, float]]:
    """(causes, figures): the least true clearance of the reference [m], the largest tracking error [m] and
    heading error [rad], and the largest unexplained fall of the sensed d_o in one cycle [m] over the window."""
    t = trace["t"]
    recent = t >= t[-1] - window
    found = []
    by_time = dict(log)
    ref_clear, errors, heading_errors = [], [], []
    for k in np.flatnonzero(recent):
        traj = by_time.get(float(t[k]))
        if traj is None:
            continue
        ahead = np.arange(float(t[k]), min(float(t[k]) + 1.0, traj.t_final), 0.05)
        poses = [_pose(traj, float(tau)) for tau in ahead] or [_pose(traj, float(t[k]))]
        ref_clear += [footprint(pose) for pose in poses]
        ref, heading = np.array(poses[0][:2]), poses[0][2]
        errors.append(float(np.hypot(trace["x"][k] - ref[0], trace["y"][k] - ref[1])))
        heading_errors.append(abs(math.remainder(float(trace["theta"][k]) - heading, 2.0 * math.pi)))
    if ref_clear and min(ref_clear) <= REFERENCE_CONTACT_M:
        found.append("reference_close")
    if (errors and max(errors) > TRACKING_ERROR_M) or (heading_errors and max(heading_errors) > HEADING_ERROR_RAD):
        found.append("tracking_error")
    d_o, v = trace["d_o"], trace["v"]
    drops = np.diff(d_o) < -(np.abs(v[:-1]) * dt + SENSING_JUMP_M)
    if np.any(drops & recent[1:]):
        found.append("newly_sensed")
    unexplained = -(np.diff(d_o) + np.abs(v[:-1]) * dt)
    figures = {"reference_clearance": min(ref_clear, default=math.nan), "tracking_error": max(errors, default=0.0),
               "heading_error": max(heading_errors, default=0.0),
               "sensed_drop": float(np.max(unexplained[recent[1:]], initial=0.0))}
    return found, figures


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--controller", default=ControllerName.mpc.value)
    parser.add_argument("--cbf", default=CbfMode.none.value)
    parser.add_argument("--alpha", type=float, default=None)
    parser.add_argument("--worlds", default="test", help="own world spec: test, train, all or ids")
    parser.add_argument("--trial", type=int, default=0)
    parser.add_argument("--window", type=float, default=1.5, help="seconds before the contact to look at")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    args = parser.parse_args()
    cfg = load_config(overrides=args.overrides)
    episode_mod.Planner = RecordingPlanner  # type: ignore[misc]
    worker = EpisodeWorker(WorkerSetup.of(cfg))
    _, selector = worldset.parse_world_spec(args.worlds)
    worlds = worldset.select_worlds(worldset.load_project_worlds(), worldset.project_split(), selector)
    tally: Counter[str] = Counter()
    collisions = episodes = 0
    for world in worlds:
        RecordingPlanner.log = []
        job = Job(world=world, controller=args.controller, cbf=args.cbf, trial=args.trial,
                  seed=episode_seed(0, world, args.trial), alpha=args.alpha)
        result = worker.run(job)
        episodes += 1
        if result.meta["outcome"] != Outcome.collision:
            continue
        collisions += 1
        footprint = FootprintClearance(cfg.robot.length, cfg.robot.width, barn.world_geometry(world.grid))
        found, figures = causes(result.trace, RecordingPlanner.log, footprint, args.window, cfg.rates.control_dt)
        tally.update(found or ["unexplained"])
        shown = " ".join(f"{k}={v:.3f}" for k, v in figures.items())
        print(f"world {world.world_id:3d} t={result.meta['sim_time']:5.1f} s: {', '.join(found) or 'unexplained'}"
              f" ({shown})")
    print(f"{collisions} collisions in {episodes} episodes: "
          + ", ".join(f"{k} {v}" for k, v in sorted(tally.items()) if v))
    print(json.dumps({"script": "collision_causes", "controller": args.controller, "cbf": args.cbf,
                      "alpha": args.alpha, "episodes": episodes, "collisions": collisions,
                      "causes": {k: v for k, v in tally.items() if v}}))


if __name__ == "__main__":
    main()
