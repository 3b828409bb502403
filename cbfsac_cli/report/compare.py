"""A paired comparison of two sets of episodes on the (world, trial, seed) they both hold: B against A.

Whether one configuration beats another is a paired question: the same world, trial and seed met by both. Each
figure is a mean over the common pairs, with its 95 % interval over worlds (report.intervals: a cluster
bootstrap that resamples worlds with all their pairs):
- the differences B - A in success and collision rate and in BARN score;
- the time-to-goal ratio B / A on the pairs both finished (sum of B's times over sum of A's);
- counts of the pairs only A finished, only B finished, both failed, both finished.

Pure: pandas and numpy only (report.intervals for the bounds).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from cbfsac_cli.errors import UsageError
from cbfsac_cli.modes import Outcome
from cbfsac_cli.report.intervals import SEED, Interval, paired_intervals, ratio_interval

#: What makes two episodes a pair.
PAIR_KEY: list[str] = ["world_set", "world_id", "trial", "seed"]


@dataclass(frozen=True)
class Difference:
    """A figure of A and of B on the common pairs, B - A, and the interval over worlds of B - A."""

    a: float
    b: float
    difference: float
    interval: Interval


@dataclass(frozen=True)
class Comparison:
    """B against A on their common pairs (module doc): pairs and worlds counted, success, collision and BARN score
    differences, the time ratio B / A on both_succeed pairs with its interval, and the outcome counts."""

    pairs: int
    worlds: int
    success: Difference
    collision: Difference
    barn_score: Difference
    time_ratio: float
    time_ratio_interval: Interval
    a_only: int
    b_only: int
    both_fail: int
    both_succeed: int

    def as_dict(self) -> dict[str, object]:
        """JSON-ready: NaN as None."""
        def num(v: float) -> float | None:
            return None if math.isnan(v) else float(v)

        def diff(d: Difference) -> dict[str, object]:
            return {"a": num(d.a), "b": num(d.b), "difference": num(d.difference),
                    "interval": [num(d.interval[0]), num(d.interval[1])]}

        return {"pairs": self.pairs, "worlds": self.worlds, "success": diff(self.success),
                "collision": diff(self.collision), "barn_score": diff(self.barn_score),
                "time_ratio": num(self.time_ratio),
                "time_ratio_interval": [num(self.time_ratio_interval[0]), num(self.time_ratio_interval[1])],
                "a_only": self.a_only, "b_only": self.b_only, "both_fail": self.both_fail,
                "both_succeed": self.both_succeed}


def pairs(a: pd.DataFrame, b: pd.DataFrame) -> pd.DataFrame:
    """One row per common (world_set, world_id, trial, seed): outcome, barn_score and sim_time of A (_a) and B
    (_b). A key held twice by one side (two runs pooled) keeps its first episode there."""
    columns = [*PAIR_KEY, "outcome", "barn_score", "sim_time"]

    def side(frame: pd.DataFrame) -> pd.DataFrame:
        part = frame[columns].copy()
        part["world_id"] = part["world_id"].astype(int)
        part["trial"] = part["trial"].astype(int)
        part["seed"] = pd.to_numeric(part["seed"], errors="coerce").astype("Int64")
        return part.drop_duplicates(PAIR_KEY, keep="first")

    return side(a).merge(side(b), on=PAIR_KEY, suffixes=("_a", "_b"), how="inner")


def compare(a: pd.DataFrame, b: pd.DataFrame, seed: int = SEED) -> Comparison:
    """B against A (module doc). UsageError when the two hold no common (world, trial, seed)."""
    joined = pairs(a, b)
    if joined.empty:
        raise UsageError("the two sets of episodes hold no common (world, trial, seed) pair: compare runs of the "
                         "same worlds, trials and --seed")
    ok_a = (joined["outcome_a"] == Outcome.success).to_numpy()
    ok_b = (joined["outcome_b"] == Outcome.success).to_numpy()
    hit_a = (joined["outcome_a"] == Outcome.collision).to_numpy().astype(float)
    hit_b = (joined["outcome_b"] == Outcome.collision).to_numpy().astype(float)
    score_a = pd.to_numeric(joined["barn_score_a"], errors="coerce").fillna(0.0).to_numpy()
    score_b = pd.to_numeric(joined["barn_score_b"], errors="coerce").fillna(0.0).to_numpy()
    both = ok_a & ok_b
    frame = pd.DataFrame({
        "world_set": joined["world_set"], "world_id": joined["world_id"],
        "success": ok_b.astype(float) - ok_a.astype(float), "collision": hit_b - hit_a, "barn_score": score_b - score_a,
        "time_a": np.where(both, pd.to_numeric(joined["sim_time_a"], errors="coerce"), np.nan),
        "time_b": np.where(both, pd.to_numeric(joined["sim_time_b"], errors="coerce"), np.nan),
    })
    bounds = paired_intervals(frame, ["success", "collision", "barn_score"], seed=seed)
    timed = frame.dropna(subset=["time_a", "time_b"])
    ratio = float(timed["time_b"].sum() / timed["time_a"].sum()) if len(timed) else math.nan
    return Comparison(
        pairs=len(joined), worlds=int(joined[["world_set", "world_id"]].drop_duplicates().shape[0]),
        success=Difference(float(ok_a.mean()), float(ok_b.mean()), float(frame["success"].mean()),
                           bounds["success"]),
        collision=Difference(float(hit_a.mean()), float(hit_b.mean()), float(frame["collision"].mean()),
                             bounds["collision"]),
        barn_score=Difference(float(score_a.mean()), float(score_b.mean()), float(frame["barn_score"].mean()),
                              bounds["barn_score"]),
        time_ratio=ratio, time_ratio_interval=ratio_interval(timed, "time_b", "time_a", seed=seed),
        a_only=int((ok_a & ~ok_b).sum()), b_only=int((ok_b & ~ok_a).sum()), both_fail=int((~ok_a & ~ok_b).sum()),
        both_succeed=int(both.sum()),
    )


#: Columns against_best_constant adds to Table I.
BEST_CONST_COLUMNS: list[str] = ["best_const", "best_const_pairs", "barn_vs_best", "barn_vs_best_low",
                                 "barn_vs_best_high", "success_vs_best", "success_vs_best_low", "success_vs_best_high"]


def against_best_constant(table1: pd.DataFrame, rows: pd.DataFrame, sweep: pd.DataFrame,
                          run_alphas: dict[int, float], seed: int = SEED) -> pd.DataFrame:
    """Table I with BEST_CONST_COLUMNS: each row against the best constant alpha of its controller and robot (the
    highest BARN score among its sweep's alphas and its const row), paired on their common episodes (B = the row,
    A = the best constant). `rows`: Table I's episodes (normalised); `sweep`: the sweep runs' episodes."""
    from cbfsac_cli.report.tables import barn_mean

    out = table1.copy()
    for column in BEST_CONST_COLUMNS:
        out[column] = None if column == "best_const" else math.nan
    for (controller, robot), part in out.groupby(["controller", "robot"], sort=False):
        candidates: dict[str, pd.DataFrame] = {}
        mine = sweep[(sweep["controller"] == controller) & (sweep["robot"] == robot) & (sweep["cbf_mode"] == "const")]
        for run_id, episodes in mine.groupby("run_id"):
            candidates[f"alpha {run_alphas[int(run_id)]:g}"] = episodes
        const = rows[(rows["controller"] == controller) & (rows["robot"] == robot) & (rows["cbf_mode"] == "const")]
        if not const.empty:
            candidates["const row"] = const
        if not candidates:
            continue
        name = max(candidates, key=lambda k: barn_mean(candidates[k]))
        best = candidates[name]
        for index, row in part.iterrows():
            episodes = rows[(rows["controller"] == controller) & (rows["robot"] == robot)
                            & (rows["cbf_mode"] == row["cbf_mode"])]
            out.at[index, "best_const"] = name
            try:
                result = compare(best, episodes, seed=seed)
            except UsageError:  # no common (world, trial, seed): nothing to set beside the best constant
                continue
            out.loc[index, BEST_CONST_COLUMNS[1:]] = [result.pairs, result.barn_score.difference,
                                                      *result.barn_score.interval, result.success.difference,
                                                      *result.success.interval]
    return out
