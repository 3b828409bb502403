"""Evaluation runs: the (world x trial) jobs of one or more Table-I rows, recorded as one eval run, resumable."""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass

import pandas as pd
from sqlalchemy.engine import Engine

from cbfsac_cli import __version__
from cbfsac_cli.errors import PolicyBlobError, UsageError
from cbfsac_cli.geometry import barn
from cbfsac_cli.geometry.world import World
from cbfsac_cli.modes import ZCBF_CONTROLLERS, CbfMode, ControllerName, Outcome, row_label
from cbfsac_cli.report import intervals
from cbfsac_cli.runtime import policy
from cbfsac_cli.runtime.execution.executor import EpisodeExecutor
from cbfsac_cli.runtime.execution.pool import Job, episode_seed
from cbfsac_cli.runtime.params import run_alpha
from cbfsac_cli.store import episodes as episode_store
from cbfsac_cli.store import runs


@dataclass(frozen=True)
class EvalRow:
    """One configuration to evaluate (a row of the paper's Table I)."""

    controller: str
    cbf: str
    robot: str = "jackal"
    alpha: float | None = None
    policy_version: int | None = None

    @property
    def label(self) -> str:
        """The row's display name, e.g. "MPC const alpha", "DWA" or "MPC SAC (spot)" (robots but the Jackal named)."""
        return row_label(self.controller, self.cbf, None if self.robot == "jackal" else self.robot)


#: The robot profile Table I also runs MPC's SAC policy on (trained on the Jackal: how it transfers).
TRANSFER_ROBOT: str = "spot"


def table_one_rows(sac_versions: Mapping[str, int]) -> list[EvalRow]:
    """Every row of the paper's Table I (`cbfsac eval --matrix`), in the order they run: for each controller with
    a ZCBF, no ZCBF, constant alpha and the hand schedule, then SAC with its policy version in `sac_versions` (a
    controller without one has no SAC rows), MPC's also on TRANSFER_ROBOT; last DWA."""
    rows: list[EvalRow] = []
    for ctrl in ZCBF_CONTROLLERS:
        rows += [EvalRow(ctrl, mode) for mode in (CbfMode.none.value, CbfMode.const.value, CbfMode.schedule.value)]
        version = sac_versions.get(ctrl)
        if version is None:
            continue
        rows.append(EvalRow(ctrl, CbfMode.sac.value, policy_version=version))
        if ctrl == ControllerName.mpc:
            rows.append(EvalRow(ctrl, CbfMode.sac.value, robot=TRANSFER_ROBOT, policy_version=version))
    rows.append(EvalRow(ControllerName.dwa.value, CbfMode.none.value))
    return rows


def table_one(engine: Engine, on_skip: Callable[[str, Exception], None] | None = None
              ) -> tuple[list[EvalRow], dict[int, bytes]]:
    """Table I's rows (table_one_rows) with the newest policy of each controller with a ZCBF, and those policies'
    weights by version. on_skip(controller, error): a controller whose SAC rows are left out, for want of a
    policy (UsageError) or for unreadable weights (PolicyBlobError); the other rows still run."""
    versions: dict[str, int] = {}
    blobs: dict[int, bytes] = {}
    for ctrl in ZCBF_CONTROLLERS:
        try:
            version, blob, _ = policy.resolve(engine, policy.LATEST, ctrl)
        except (UsageError, PolicyBlobError) as exc:
            if on_skip is not None:
                on_skip(ctrl, exc)
            continue
        versions[ctrl], blobs[version] = version, blob
    return table_one_rows(versions), blobs


def plan_jobs(rows: Sequence[EvalRow], worlds: Sequence[World], trials: int, seed: int) -> list[Job]:
    """Every (row, world, trial) job; a (world, trial) gets the same seed in every row."""
    return [
        Job(world=w, controller=r.controller, cbf=r.cbf, trial=t, seed=episode_seed(seed, w, t), robot=r.robot,
            alpha=r.alpha, policy_version=r.policy_version)
        for t in range(trials) for w in worlds for r in rows
    ]


def signature(rows: Sequence[EvalRow], worlds: Sequence[World], trials: int, seed: int) -> dict[str, object]:
    """What makes two eval commands the same run for --resume."""
    return {"rows": [asdict(r) for r in rows], "worlds": [w.key for w in worlds], "trials": trials, "seed": seed}


def find_resumable(engine: Engine, sig: dict[str, object]) -> int | None:
    """The newest eval run with this signature, or None."""
    for run in reversed(runs.list_runs(engine, kind="eval")):
        try:
            notes = json.loads(run.notes or "{}")
        except json.JSONDecodeError:
            continue
        if notes.get("signature") == sig:
            return run.id
    return None


@dataclass
class EvalPlan:
    run_id: int
    todo: list[Job]
    done_before: int
    total: int


def open_eval_run(engine: Engine, jobs: Sequence[Job], sig: dict[str, object], command: str, config_json: str,
                  resume: bool, notes: dict[str, object] | None = None) -> EvalPlan:
    """Start a new eval run, or with `resume` continue the newest one with the same signature (UsageError when
    there is none). notes: more
    entries for a new run's notes beside the signature (e.g. a sweep's mark)."""
    runs.reap_crashed(engine)  # a run whose process died shows as crashed, and may be resumed
    run_id = find_resumable(engine, sig) if resume else None
    if resume and run_id is None:  # a typo in the command must not start a new run where the user meant to finish one
        raise UsageError("--resume: no eval run in this store matches this command (its rows, worlds, trials, seed "
                         "and config); run it without --resume to start one")
    if run_id is not None:
        runs.claim_run(engine, run_id)  # refused while another live process runs it
    if run_id is None:
        rows = sig.get("rows")
        alpha = run_alpha(rows, json.loads(config_json)) if isinstance(rows, list) else None
        run_id = runs.start_run(engine, "eval", command, config_json, __version__,
                                notes=json.dumps({"signature": sig, **(notes or {})}), alpha=alpha)
        done: set[episode_store.EpisodeKey] = set()
    else:
        done = episode_store.finished_keys(engine, run_id)
    todo = [job for job in jobs if job.key not in done]
    return EvalPlan(run_id=run_id, todo=todo, done_before=len(jobs) - len(todo), total=len(jobs))


def execute(engine: Engine, plan: EvalPlan, executor: EpisodeExecutor,
            on_episode: Callable[[Job, dict[str, object]], None] | None = None) -> None:
    """Run the plan's jobs on `executor`, each episode recorded as it finishes (where the executor runs it, or
    here); the run is marked done, interrupted (Ctrl-C, SIGTERM) or failed with the reason."""
    status, reason = "interrupted", None
    try:
        for job, result in executor.run(plan.todo, record_into=plan.run_id):
            if on_episode is not None:
                on_episode(job, result.meta)
        status = "done"
    except Exception as exc:
        status, reason = "failed", runs.failure_reason(exc)
        raise
    finally:
        runs.end_run(engine, plan.run_id, status, reason=reason)


def summarise(frame: pd.DataFrame) -> dict[str, object]:
    """Success / collision / timeout rates, mean BARN score and time of a set of episodes, with the 95 %
    intervals over worlds of each (report.intervals: <figure>_world, a (low, high) pair)."""
    n = int(len(frame))
    if n == 0:
        return {"episodes": 0, "worlds": 0, "success_rate": None, "collision_rate": None, "timeout_rate": None,
                "mean_barn_score": None, "mean_barn_score_4ot": None, "mean_sim_time_success": None,
                "mean_wall_time": None} | {f"{name}_world": None for name in intervals.FIGURES}
    outcome = frame["outcome"]
    # BARN averages the score per world first, then across worlds.
    per_world = frame.groupby(["world_set", "world_id"])["barn_score"].mean()
    per_world_4ot = barn.rescore(frame["barn_score"]).groupby([frame["world_set"], frame["world_id"]]).mean()
    success = frame[outcome == Outcome.success]
    bounds = intervals.world_intervals(frame)
    return {
        "episodes": n,
        "worlds": int(len(per_world)),
        "success_rate": float((outcome == Outcome.success).mean()),
        "collision_rate": float((outcome == Outcome.collision).mean()),
        "timeout_rate": float((outcome == Outcome.timeout).mean()),
        "mean_barn_score": float(per_world.mean()),
        "mean_barn_score_4ot": float(per_world_4ot.mean()),  # the 2022-2023 clip at 4 OT: at most 0.25
        "mean_sim_time_success": float(success["sim_time"].mean()) if len(success) else None,
        "mean_wall_time": float(frame["wall_time"].mean()),
    } | {f"{name}_world": intervals.json_interval(*bounds[name]) for name in intervals.FIGURES}
