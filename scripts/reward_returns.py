"""What the reward says of each outcome: the discounted return sum_k gamma^k r_k of real episodes, grouped by
outcome (success, timeout = a stall, collision), under the paper's reward and the configured one (issue 13:
the returns must rank success > stall > collision, or a learner is taught to stall).

    .venv/bin/python scripts/reward_returns.py [--rows mpc:none,mpc:const,pd:const] [--worlds train]
                                               [--trial 0] [--set key=value ...]

Runs the episodes in this process through the real EpisodeWorker (the code path of `cbfsac eval`) and reads
every step's inputs to the reward, then scores each reward variant of VARIANTS (a ladder from the paper's
reward to the shipped default, one departure at a time: progress form, the input psi reads, the collision
reward, the d_o term's form, the goal and time cost) on the same steps (a timeout's tail is not bootstrapped,
so a stall's figure is what its 100 s earned). Rows without a ZCBF score alpha at its upper bound with alpha_dot
0 and psi read at the input they applied (their collisions are the ones a learner's reward must price). Prints
a table, then ONE line of JSON.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import pickle
import statistics
import sys
import time
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cbfsac_cli import worldset  # noqa: E402
from cbfsac_cli.config import load_config  # noqa: E402
from cbfsac_cli.control.one_step import OneStepCertificate  # noqa: E402
from cbfsac_cli.control.qp_filter import QPFilter, tightened_bounds  # noqa: E402
from cbfsac_cli.control.trackers import wanted_constraint  # noqa: E402
from cbfsac_cli.planning.progress import route_speed  # noqa: E402
from cbfsac_cli.rl.reward import compute_reward, discounted_return  # noqa: E402
from cbfsac_cli.runtime import params  # noqa: E402
from cbfsac_cli.runtime.episode.loop import EpisodeLoop  # noqa: E402
from cbfsac_cli.runtime.execution.pool import EpisodeWorker, Job, WorkerSetup, episode_seed  # noqa: E402
from cbfsac_cli.sim.env import Status  # noqa: E402

OUTCOMES = ("success", "timeout", "collision")


@dataclasses.dataclass(frozen=True)
class Variant:
    """A reward to score: the progress form, the d_o term's form and cap [m], the input psi reads, the collision
    reward, the goal reward and the time cost per step (the reward.* values of those names)."""

    progress: str
    d_o_form: str
    d_o_cap: float
    psi_input: str
    collision: float
    goal: float
    time_cost: float


#: From the paper's reward to the shipped default, one departure at a time (docs/reward-and-state.md).
VARIANTS = {
    "the paper's": Variant("trajectory", "level", 0.0, "applied", -100.0, 0.0, 0.0),
    "progress speed": Variant("speed", "level", 0.0, "applied", -100.0, 0.0, 0.0),
    "+ psi wanted": Variant("speed", "level", 0.0, "wanted", -100.0, 0.0, 0.0),
    "+ collision -500 (last default)": Variant("speed", "level", 0.0, "wanted", -500.0, 0.0, 0.0),
    "+ d_o shaped": Variant("speed", "shaped", 0.0, "wanted", -500.0, 0.0, 0.0),
    "+ goal 500, time 1": Variant("speed", "shaped", 0.0, "wanted", -500.0, 500.0, 1.0),
    "+ collision -1000": Variant("speed", "shaped", 0.0, "wanted", -1000.0, 500.0, 1.0),
    "+ psi applied (the default)": Variant("speed", "shaped", 0.0, "applied", -1000.0, 500.0, 1.0),
}

_steps: list[dict[str, object]] = []
_CERTIFICATE: OneStepCertificate | None = None
_original_reward = EpisodeLoop.reward
_BOX = None  # the robot's input bounds (params.input_bounds), set by _record


def _recording_reward(self, now, nxt, step, decision, status):  # noqa: ANN001, ANN202
    """EpisodeLoop.reward, keeping what every variant needs of this step."""
    p, s, bounds, dt = nxt.p, nxt.state, self.ep.alpha_bounds, self.dt
    c_wanted = step.cbf_constraint_wanted
    if decision is None and _CERTIFICATE is not None:
        # no ZCBF acted: the condition at alpha's upper bound, read at the input applied (= the one wanted)
        box = tightened_bounds(_BOX, float(p.x[3]), dt)
        c_wanted = wanted_constraint(_CERTIFICATE, p, step.u, bounds.alpha_max, box)
    _steps.append({"d_o": p.d_o, "d_o_before": now.p.d_o, "h": p.h, "collided": status is Status.COLLISION,
                   "arrived": status is Status.SUCCESS, "manoeuvre": step.manoeuvre, "bounds": bounds, "dt": dt,
                   "rho_trajectory": s.rho, "rho_speed": route_speed(p.traj, p.x, self.ep.v_max),
                   "c_applied": step.cbf_constraint, "c_wanted": c_wanted,
                   "alpha_dot": decision.alpha_dot if decision is not None else 0.0,
                   "unclipped": float(decision.alpha_unclipped or 0.0) if decision is not None else s.alpha})
    return _original_reward(self, now, nxt, step, decision, status)


def variant_return(steps: list[dict[str, object]], variant: Variant, base, gamma: float) -> float:  # noqa: ANN001
    weights = dataclasses.replace(base, d_o_form=variant.d_o_form, d_o_cap=variant.d_o_cap,
                                  collision_reward=variant.collision, goal_reward=variant.goal,
                                  time_cost=variant.time_cost, gamma=gamma)
    rewards = []
    for k in steps:
        c = float(k["c_wanted"] if variant.psi_input == "wanted" else k["c_applied"])  # type: ignore[arg-type]
        r, _ = compute_reward(d_o=k["d_o"], rho=k[f"rho_{variant.progress}"], alpha_dot=k["alpha_dot"],  # type: ignore[arg-type]
                              alpha_unclipped=k["unclipped"], bounds=k["bounds"], dt=k["dt"],  # type: ignore[arg-type]
                              cbf_constraint=c if math.isfinite(c) else 0.0, h=k["h"],  # type: ignore[arg-type]
                              collided=bool(k["collided"]), weights=weights,
                              d_o_before=float(k["d_o_before"]), arrived=bool(k["arrived"]),  # type: ignore[arg-type]
                              manoeuvre=bool(k["manoeuvre"]))
        rewards.append(r)
    return discounted_return(rewards, gamma)


def _record(cfg, args: argparse.Namespace) -> list[tuple[str, list[dict[str, object]]]]:  # noqa: ANN001
    """(outcome, the reward's inputs per step) of each episode of the rows on the worlds."""
    EpisodeLoop.reward = _recording_reward  # type: ignore[method-assign]
    global _CERTIFICATE, _BOX
    _BOX = params.input_bounds(cfg)
    _CERTIFICATE = OneStepCertificate(params.barrier(cfg), QPFilter(params.filter_params(cfg)), cfg.rates.control_dt)
    worker = EpisodeWorker(WorkerSetup.of(cfg))
    _, selector = worldset.parse_world_spec(args.worlds)
    worlds = worldset.select_worlds(worldset.load_project_worlds(), worldset.project_split(), selector)
    episodes = []
    for row in args.rows.split(","):
        controller, cbf = row.split(":")
        for world in worlds:
            _steps.clear()
            job = Job(world=world, controller=controller, cbf=cbf, trial=args.trial,
                      seed=episode_seed(0, world, args.trial))
            outcome = str(worker.run(job).meta["outcome"])
            episodes.append((outcome, list(_steps)))
    return episodes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", default="mpc:none,mpc:const,pd:none,pd:const",
                        help="controller:cbf pairs, comma-separated (cbf none, const or schedule)")
    parser.add_argument("--worlds", default="train", help="own world spec: test, train, all or ids")
    parser.add_argument("--trial", type=int, default=0)
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--save", type=Path, help="keep the recorded steps here (pickle), to rescore with --load")
    parser.add_argument("--load", type=Path, help="rescore steps recorded by an earlier --save (runs nothing)")
    args = parser.parse_args()
    cfg = load_config(overrides=args.overrides)
    start = time.perf_counter()
    episodes = pickle.loads(args.load.read_bytes()) if args.load else _record(cfg, args)
    if args.save:
        args.save.write_bytes(pickle.dumps(episodes))
    base, gamma = params.reward_weights(cfg), cfg.sac.gamma
    returns: dict[str, dict[str, list[float]]] = {name: defaultdict(list) for name in VARIANTS}
    for outcome, steps in episodes:
        for name, variant in VARIANTS.items():
            returns[name][outcome].append(variant_return(steps, variant, base, gamma))
    source = f"steps from {args.load}" if args.load else f"rows {args.rows} on {args.worlds}, trial {args.trial}"
    print(f"gamma {gamma}; {source}; mean [min, max] n per outcome")
    print(f"{'reward':<33}" + "".join(f"{o:>28}" for o in OUTCOMES) + "  ranks")
    figures = []
    for name, variant in VARIANTS.items():
        by_outcome = returns[name]
        means = {o: statistics.fmean(by_outcome[o]) for o in OUTCOMES if by_outcome.get(o)}
        pairs = zip(OUTCOMES, OUTCOMES[1:], strict=False)
        ranks = all(means.get(a, math.inf) > means.get(b, -math.inf) for a, b in pairs)
        cells = [f"{means[o]:9.1f} [{min(by_outcome[o]):7.1f},{max(by_outcome[o]):7.1f}] n{len(by_outcome[o]):<3d}"
                 if o in means else "-" for o in OUTCOMES]
        print(f"{name:<33}" + "".join(f"{c:>28}" for c in cells) + f"  {'yes' if ranks else 'no'}")
        figures.append({"reward": name, **dataclasses.asdict(variant),
                        "mean": {o: round(m, 1) for o, m in means.items()},
                        "n": {o: len(by_outcome[o]) for o in means}, "ranks": ranks})
    wall = time.perf_counter() - start
    print(json.dumps({"script": "reward_returns", "rows": args.rows, "worlds": args.worlds,
                      "overrides": args.overrides, "variants": figures, "wall_s": round(wall, 1)}))


if __name__ == "__main__":
    main()
