"""The report's tables from an episodes frame: Table I, per-world statistics, SAC - const differences.

Pure: pandas and numpy only; the input is `cbfsac_cli.store.episodes_frame` (one row per episode) and the
outputs are plain DataFrames, so every number here can be checked against the episodes it came from.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import pandas as pd

from cbfsac_cli.geometry import barn
from cbfsac_cli.modes import OUTCOMES, ZCBF_CONTROLLERS, CbfMode, ControllerName, Outcome
from cbfsac_cli.modes import row_label as _row_label
from cbfsac_cli.report.intervals import INTERVAL_COLUMNS, interval_columns, wilson_interval

#: Robot of an episode recorded without one (episodes before the robot column was filled).
DEFAULT_ROBOT: str = "jackal"


def row_label(controller: str, cbf_mode: str, robot: str = DEFAULT_ROBOT) -> str:
    """Display name of a Table I row, e.g. "MPC SAC" or "PD const alpha (spot)"."""
    return _row_label(controller, cbf_mode, None if robot == DEFAULT_ROBOT else robot)


def _paper_row(controller: ControllerName, cbf_mode: CbfMode, success: float | None, robot: str = DEFAULT_ROBOT
               ) -> tuple[tuple[str, str, str], tuple[str, float | None]]:
    key = (controller.value, cbf_mode.value, robot)
    return key, (row_label(*key), success)


_MPC, _PD, _DWA = ControllerName.mpc, ControllerName.pd, ControllerName.dwa
#: Table I rows in the order `cbfsac eval --matrix` runs and prints them (runtime.execution.evaluate.table_one_rows):
#: (controller, cbf_mode, robot) -> (label, paper success rate or None). The schedule rows (`cbfsac eval --cbf
#: schedule`, the hand schedule) are ours beside the paper's.
TABLE_ONE_ROWS: dict[tuple[str, str, str], tuple[str, float | None]] = dict([
    _paper_row(_MPC, CbfMode.none, 0.71),
    _paper_row(_MPC, CbfMode.const, 0.78),
    _paper_row(_MPC, CbfMode.schedule, None),
    _paper_row(_MPC, CbfMode.sac, 0.98),
    _paper_row(_MPC, CbfMode.sac, None, robot="spot"),
    _paper_row(_PD, CbfMode.none, 0.65),
    _paper_row(_PD, CbfMode.const, 0.68),
    _paper_row(_PD, CbfMode.schedule, None),
    _paper_row(_PD, CbfMode.sac, 0.72),
    _paper_row(_DWA, CbfMode.none, 0.59),
])

#: Columns that identify a Table I row.
ROW_KEY: list[str] = ["controller", "cbf_mode", "robot"]
#: Columns that identify a world.
WORLD_KEY: list[str] = ["world_set", "world_id"]


def normalise(episodes: pd.DataFrame) -> pd.DataFrame:
    """A copy with robot filled (None -> jackal), world_id as int and a `label` column."""
    frame = episodes.copy()
    frame["robot"] = frame["robot"].where(frame["robot"].notna(), DEFAULT_ROBOT).astype(str)
    frame["world_id"] = frame["world_id"].astype(int)
    frame["label"] = [row_label(c, m, r) for c, m, r in frame[ROW_KEY].itertuples(index=False)]
    return frame


def _order(keys: list[tuple[str, str, str]]) -> list[tuple[str, str, str]]:
    """Table I's row order (eval --matrix's) first, then any other rows alphabetically."""
    canonical = list(TABLE_ONE_ROWS)
    known = [key for key in canonical if key in keys]
    return known + sorted(key for key in keys if key not in TABLE_ONE_ROWS)


def barn_mean(frame: pd.DataFrame, fastest: float = barn.FASTEST_OT) -> float:
    """Mean BARN score as BARN computes it: per world first, then across worlds (NaN scores ignored); with T
    clipped below at `fastest` OT (2: today's score, 4: the 2022-2023 Challenge's, geometry.barn.rescore)."""
    scores = pd.to_numeric(frame["barn_score"], errors="coerce")
    if fastest != barn.FASTEST_OT:
        scores = scores.clip(upper=1.0 / fastest)
    per_world = scores.groupby([frame[key] for key in WORLD_KEY]).mean()
    return float(per_world.mean()) if per_world.notna().any() else math.nan


def _row_stats(group: pd.DataFrame) -> dict[str, object]:
    """Counts, rates, Wilson bounds and BARN mean of one row's episodes."""
    n = len(group)
    outcome = group["outcome"]
    successes = int((outcome == Outcome.success).sum())
    low, high = wilson_interval(successes, n)
    return {
        "episodes": n,
        "worlds": int(group[WORLD_KEY].drop_duplicates().shape[0]),
        "successes": successes,
        "success_rate": successes / n,
        "ci_low": low,
        "ci_high": high,
        "collision_rate": float((outcome == Outcome.collision).mean()),
        "timeout_rate": float((outcome == Outcome.timeout).mean()),
        "mean_barn_score": barn_mean(group),
        "mean_barn_score_4ot": barn_mean(group, barn.FASTEST_OT_2022),
        "runs": ", ".join(str(r) for r in sorted(group["run_id"].astype(int).unique())),
        **interval_columns(group),
    }


TABLE_ONE_COLUMNS: list[str] = [
    "label", *ROW_KEY, "episodes", "worlds", "successes", "success_rate", "ci_low", "ci_high", "collision_rate",
    "timeout_rate", "mean_barn_score", "mean_barn_score_4ot", "paper_success_rate", "runs", *INTERVAL_COLUMNS,
]


def table_one(episodes: pd.DataFrame) -> pd.DataFrame:
    """Table I: one row per (controller, cbf_mode, robot) present, in eval --matrix's order, with the paper's
    success rate beside it. Every episode of a row counts, whichever run recorded it (`runs` lists them)."""
    frame = normalise(episodes)
    groups = {key: group for key, group in frame.groupby(ROW_KEY)}
    rows = []
    for key in _order(list(groups)):
        paper = TABLE_ONE_ROWS.get(key, (None, None))[1]
        rows.append({"label": row_label(*key), **dict(zip(ROW_KEY, key, strict=True)), **_row_stats(groups[key]),
                     "paper_success_rate": math.nan if paper is None else paper})
    return pd.DataFrame(rows, columns=TABLE_ONE_COLUMNS)


def missing_rows(table: pd.DataFrame) -> list[tuple[str, str]]:
    """(label, the command that would fill it) for each Jackal Table I row the table lacks."""
    present = set(table[ROW_KEY].itertuples(index=False, name=None))
    hints = []
    for (controller, mode, robot), (label, _) in TABLE_ONE_ROWS.items():
        if (controller, mode, robot) in present:
            continue
        command = f"cbfsac eval --controller {controller}"
        command += "" if controller == ControllerName.dwa else f" --cbf {mode}"
        command += "" if robot == DEFAULT_ROBOT else f" --robot {robot}"
        command += " --worlds test --trials 5"
        if mode == CbfMode.sac:  # an eval of SAC needs a policy: the command that trains one comes first
            command = f"cbfsac collect --controller {controller} && {command}"
        hints.append((label, command))
    return hints


PER_WORLD_COLUMNS: list[str] = [
    "label", *ROW_KEY, *WORLD_KEY, "episodes", "successes", "success_rate", "collision_rate", "timeout_rate",
    "mean_barn_score", "mean_barn_score_4ot", "min_clearance",
]


def per_world(episodes: pd.DataFrame) -> pd.DataFrame:
    """One row per (Table I row, world): episodes, successes and rates, BARN mean, smallest clearance [m]."""
    frame = normalise(episodes)
    frame["is_success"] = frame["outcome"] == Outcome.success
    frame["is_collision"] = frame["outcome"] == Outcome.collision
    frame["is_timeout"] = frame["outcome"] == Outcome.timeout
    frame["min_clearance"] = pd.to_numeric(frame["min_clearance"], errors="coerce")
    frame["barn_score"] = pd.to_numeric(frame["barn_score"], errors="coerce")
    frame["barn_score_4ot"] = frame["barn_score"].clip(upper=1.0 / barn.FASTEST_OT_2022)
    grouped = frame.groupby(["label", *ROW_KEY, *WORLD_KEY], sort=False)
    stats = grouped.agg(
        episodes=("outcome", "size"), successes=("is_success", "sum"), success_rate=("is_success", "mean"),
        collision_rate=("is_collision", "mean"), timeout_rate=("is_timeout", "mean"),
        mean_barn_score=("barn_score", "mean"), mean_barn_score_4ot=("barn_score_4ot", "mean"),
        min_clearance=("min_clearance", "min"),
    ).reset_index()
    order = {key: i for i, key in enumerate(_order(list(set(stats[ROW_KEY].itertuples(index=False, name=None)))))}
    stats["_row"] = [order[key] for key in stats[ROW_KEY].itertuples(index=False, name=None)]
    stats = stats.sort_values(["_row", *WORLD_KEY], kind="stable").drop(columns="_row")
    stats["successes"] = stats["successes"].astype(int)
    return stats[PER_WORLD_COLUMNS].reset_index(drop=True)


SUCCESS_DIFF_COLUMNS: list[str] = [
    "controller", "robot", *WORLD_KEY, "sac_episodes", "const_episodes", "sac_success_rate", "const_success_rate",
    "difference",
]


def success_differences(worlds: pd.DataFrame, nonzero_only: bool = True) -> pd.DataFrame:
    """Fig. 4(e): per world, SAC success rate minus constant-alpha success rate, for every (controller, robot)
    having both rows; only the worlds both rows visited, and (by default) only where the difference is non-zero."""
    parts = []
    for (controller, robot), group in worlds.groupby(["controller", "robot"], sort=False):
        sac = group[group["cbf_mode"] == CbfMode.sac].set_index(WORLD_KEY)
        const = group[group["cbf_mode"] == CbfMode.const].set_index(WORLD_KEY)
        common = sac.index.intersection(const.index)
        if sac.empty or const.empty or common.empty:
            continue
        part = pd.DataFrame({
            "sac_episodes": sac.loc[common, "episodes"], "const_episodes": const.loc[common, "episodes"],
            "sac_success_rate": sac.loc[common, "success_rate"],
            "const_success_rate": const.loc[common, "success_rate"],
        }).reset_index()
        part["difference"] = part["sac_success_rate"] - part["const_success_rate"]
        part.insert(0, "robot", robot)
        part.insert(0, "controller", controller)
        parts.append(part)
    if not parts:
        return pd.DataFrame(columns=SUCCESS_DIFF_COLUMNS)
    diffs = pd.concat(parts, ignore_index=True)
    if nonzero_only:
        # Rates of equal episode counts differ by multiples of 1/n; 1e-9 only absorbs float round-off.
        diffs = diffs[diffs["difference"].abs() > 1e-9]
    return diffs.sort_values(["controller", "robot", *WORLD_KEY], kind="stable")[SUCCESS_DIFF_COLUMNS].reset_index(
        drop=True)


def wall_times(episodes: pd.DataFrame) -> pd.DataFrame:
    """Per Table I row: wall time per episode [s] (mean, median, p95, max) and the stored per-episode solve-time
    medians [ms] (median over episodes), from the episodes table alone."""
    frame = normalise(episodes)
    frame["wall_time"] = pd.to_numeric(frame["wall_time"], errors="coerce")
    frame["solve_ms_median"] = pd.to_numeric(frame["solve_ms_median"], errors="coerce")
    groups = {key: group for key, group in frame.groupby(ROW_KEY)}
    rows = []
    for key in _order(list(groups)):
        group = groups[key]
        wall = group["wall_time"].dropna()
        rows.append({
            "label": row_label(*key), "episodes": len(group),
            "wall_s_mean": wall.mean(), "wall_s_median": wall.median(),
            "wall_s_p95": wall.quantile(0.95) if len(wall) else math.nan, "wall_s_max": wall.max(),
            "solve_ms_median_of_medians": group["solve_ms_median"].median(),
        })
    return pd.DataFrame(rows)


def solve_times(samples: Mapping[str, np.ndarray]) -> pd.DataFrame:
    """Per row label: per-cycle solve times [ms] pooled from the sampled traces (cycles, median, p90, p99, max)."""
    rows = []
    for label, values in samples.items():
        finite = np.asarray(values, dtype=float)
        finite = finite[np.isfinite(finite)]
        if finite.size == 0:
            continue
        rows.append({"label": label, "cycles": int(finite.size), "solve_ms_median": float(np.median(finite)),
                     "solve_ms_p90": float(np.percentile(finite, 90)),
                     "solve_ms_p99": float(np.percentile(finite, 99)), "solve_ms_max": float(finite.max())})
    return pd.DataFrame(rows, columns=["label", "cycles", "solve_ms_median", "solve_ms_p90", "solve_ms_p99",
                                       "solve_ms_max"])


def world_hardness(episodes: pd.DataFrame) -> pd.Series:
    """Per world (world_set, world_id): failure rate over every episode of every row there, in [0, 1].

    Measured from the store rather than from BARN's geometric metrics because what makes a world hard for
    these controllers is what the report is about, and it needs no world geometry.
    """
    frame = normalise(episodes)
    return 1.0 - (frame["outcome"] == Outcome.success).groupby([frame["world_set"], frame["world_id"]]).mean()


def representative_candidates(episodes: pd.DataFrame) -> list[int]:
    """Episode ids ranked as the example for Fig. 3(e)/4(f): SAC before const, MPC before PD, Jackal first,
    successes first, then the hardest world (where the const row failed most), then the lowest id."""
    frame = normalise(episodes)
    frame = frame[frame["cbf_mode"].isin([CbfMode.sac.value, CbfMode.const.value])
                  & frame["controller"].isin(list(ZCBF_CONTROLLERS))].copy()
    if frame.empty:
        return []
    hardness = world_hardness(episodes)
    const = frame[frame["cbf_mode"] == CbfMode.const]
    const_fail = 1.0 - (const["outcome"] == Outcome.success).groupby([const["world_set"], const["world_id"]]).mean()
    keys = list(zip(frame["world_set"], frame["world_id"], strict=True))
    frame["_hard"] = [float(hardness.get(key, 0.0)) for key in keys]
    frame["_const_fail"] = [float(const_fail.get(key, 0.0)) for key in keys]
    frame["_mode"] = (frame["cbf_mode"] != CbfMode.sac).astype(int)
    frame["_ctrl"] = (frame["controller"] != ControllerName.mpc).astype(int)
    frame["_robot"] = (frame["robot"] != DEFAULT_ROBOT).astype(int)
    frame["_fail"] = (frame["outcome"] != Outcome.success).astype(int)
    frame = frame.sort_values(["_mode", "_ctrl", "_robot", "_fail", "_const_fail", "_hard", "id"],
                              ascending=[True, True, True, True, False, False, True], kind="stable")
    return [int(i) for i in frame["id"]]


def companion_candidates(episodes: pd.DataFrame, episode_id: int) -> list[int]:
    """Const-alpha episodes of the same controller, robot and world as `episode_id` (same trial first)."""
    frame = normalise(episodes)
    chosen = frame[frame["id"] == episode_id]
    if chosen.empty:
        return []
    row = chosen.iloc[0]
    same = frame[(frame["controller"] == row["controller"]) & (frame["robot"] == row["robot"])
                 & (frame["world_set"] == row["world_set"]) & (frame["world_id"] == row["world_id"])
                 & (frame["cbf_mode"] == CbfMode.const) & (frame["id"] != episode_id)].copy()
    same["_other_trial"] = (same["trial"] != row["trial"]).astype(int)
    return [int(i) for i in same.sort_values(["_other_trial", "id"], kind="stable")["id"]]


@dataclass(frozen=True)
class TraceEvents:
    """Events of one episode for Fig. 3(e)/4(f).

    closest: index of the closest approach (smallest d_o), None for an empty trace; closest_t [s], closest_d [m].
    gaps: (t_start, t_end) [s] of each stretch where d_o < r_v + margin (a narrow gap), in time order.
    """

    closest: int | None
    closest_t: float
    closest_d: float
    gaps: list[tuple[float, float]]


def trace_events(t: np.ndarray, d_o: np.ndarray, r_v: float, margin: float = 0.1) -> TraceEvents:
    """Closest approach and narrow gaps (d_o below r_v + margin [m]) of a trace; NaN d_o is never narrow."""
    t = np.asarray(t, dtype=float)
    d = np.asarray(d_o, dtype=float)
    if d.size == 0 or not np.isfinite(d).any():
        return TraceEvents(None, math.nan, math.nan, [])
    closest = int(np.nanargmin(d))
    narrow = np.where(np.isfinite(d), d < r_v + margin, False).astype(np.int8)
    # Edges of the True runs: +1 where one starts, -1 one past where it ends.
    edges = np.diff(np.concatenate(([0], narrow, [0])))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
    gaps = [(float(t[s]), float(t[e])) for s, e in zip(starts, ends, strict=True)]
    return TraceEvents(closest, float(t[closest]), float(d[closest]), gaps)


def outcome_rates(episodes: pd.DataFrame) -> dict[str, object]:
    """Episodes, successes, and the success, collision and timeout rates of a set of episodes, each with its 95%
    Wilson interval (success: ci_low / ci_high as in Table I; the others: <outcome>_ci_low / _ci_high); also
    the mean time to goal of the successes [s], the mean BARN score and the infeasible control cycles per
    episode; and the 95 % intervals over worlds of the rates, the score and the time (report.intervals:
    <figure>_world_low / _high). NaN where n = 0."""
    n = len(episodes)
    outcome = episodes["outcome"]
    out: dict[str, object] = {"episodes": n, "worlds": int(episodes[WORLD_KEY].drop_duplicates().shape[0]),
                              "successes": int((outcome == Outcome.success).sum())}
    for name in OUTCOMES:
        count = int((outcome == name).sum())
        low, high = wilson_interval(count, n)
        prefix = "ci" if name == Outcome.success else f"{name}_ci"
        out |= {f"{name}_rate": count / n if n else math.nan, f"{prefix}_low": low, f"{prefix}_high": high}
    times = pd.to_numeric(episodes.loc[outcome == Outcome.success, "sim_time"], errors="coerce").dropna()
    out["mean_sim_time_success"] = float(times.mean()) if len(times) else math.nan
    # Cycles where the ZCBF constraints could not all be met, per episode (episodes that recorded the count).
    infeasible = pd.to_numeric(episodes["infeasible"], errors="coerce").dropna()
    out["infeasible_per_episode"] = float(infeasible.mean()) if len(infeasible) else math.nan
    out["mean_barn_score"] = barn_mean(episodes) if n else math.nan
    return out | interval_columns(episodes)


_RATE_COLUMNS: list[str] = [
    "episodes", "worlds", "successes", "success_rate", "ci_low", "ci_high", "collision_rate", "collision_ci_low",
    "collision_ci_high", "timeout_rate", "timeout_ci_low", "timeout_ci_high", "mean_sim_time_success",
    "infeasible_per_episode", "mean_barn_score", "runs", *INTERVAL_COLUMNS,
]
SWEEP_COLUMNS: list[str] = ["label", "controller", "robot", "alpha", *_RATE_COLUMNS]
REFERENCE_COLUMNS: list[str] = ["label", *ROW_KEY, *_RATE_COLUMNS]


def _group_stats(group: pd.DataFrame) -> dict[str, object]:
    return {**outcome_rates(group), "runs": ", ".join(str(r) for r in sorted(group["run_id"].astype(int).unique()))}


def sweep_table(episodes: pd.DataFrame, run_alphas: Mapping[int, float]) -> pd.DataFrame:
    """The alpha sweep: one row per (controller, robot, alpha) of the constant-alpha episodes of the runs in
    `run_alphas` (eval run id -> the alpha it ran), with outcome_rates; ordered by controller, robot, alpha.
    Runs of the same alpha are pooled (`runs` lists them)."""
    frame = normalise(episodes)
    frame = frame[frame["run_id"].astype(int).isin(list(run_alphas)) & (frame["cbf_mode"] == CbfMode.const)].copy()
    frame["alpha"] = [float(run_alphas[int(r)]) for r in frame["run_id"]]
    rows = []
    for (controller, robot, alpha), group in frame.groupby(["controller", "robot", "alpha"], sort=True):
        label = controller.upper() if robot == DEFAULT_ROBOT else f"{controller.upper()} ({robot})"
        rows.append({"label": label, "controller": controller, "robot": robot, "alpha": alpha,
                     **_group_stats(group)})
    return pd.DataFrame(rows, columns=SWEEP_COLUMNS)


def reference_rows(episodes: pd.DataFrame,
                   modes: tuple[str, ...] = (CbfMode.sac.value, CbfMode.schedule.value)) -> pd.DataFrame:
    """Rows with a varying alpha to set beside a sweep: one per (controller, cbf_mode in `modes`, robot)."""
    frame = normalise(episodes)
    frame = frame[frame["cbf_mode"].isin(modes)]
    groups = {key: group for key, group in frame.groupby(ROW_KEY)}
    rows = [{"label": row_label(*key), **dict(zip(ROW_KEY, key, strict=True)), **_group_stats(groups[key])}
            for key in _order(list(groups))]
    return pd.DataFrame(rows, columns=REFERENCE_COLUMNS)
