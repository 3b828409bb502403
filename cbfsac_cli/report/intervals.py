"""The tables' 95 % intervals: over worlds (a cluster bootstrap of a set of episodes, and of paired
differences), and Wilson's over episodes.

The trials of one world differ only by the LiDAR noise and the draws of the realism profile, so they are not
independent samples: a world that fails fails in most of its trials. The sample that matters is the worlds.
The intervals here resample WORLDS with all their episodes (scipy.stats.bootstrap over world indices,
percentile method, 2,000 resamples, seeded), and recompute each figure as the tables compute it:

- success, collision and timeout rates: episodes of that outcome / episodes of the resampled worlds;
- the BARN score: the mean over the resampled worlds of each world's mean score (BARN's own averaging);
- the time to goal: the mean sim_time of the successes of the resampled worlds [s].

The percentile interval of a figure that is the same in every world (0 collisions) has zero width: there is
nothing in the worlds to resample; the Wilson interval beside it (report.tables) still says how few episodes
that is. Fewer than two worlds give NaN bounds.

Pure: numpy, pandas and scipy only.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable

import numpy as np
import pandas as pd
from scipy import stats

from cbfsac_cli.modes import Outcome

#: Resamples per interval, and the seed every interval uses unless told otherwise (the same store, the same bounds).
N_RESAMPLES: int = 2000
SEED: int = 0
CONFIDENCE: float = 0.95
#: The figures an interval is given for, as the tables name them.
FIGURES: tuple[str, ...] = ("success_rate", "collision_rate", "timeout_rate", "mean_barn_score",
                            "mean_sim_time_success")
#: Columns that identify a world.
WORLD: list[str] = ["world_set", "world_id"]

Interval = tuple[float, float]
#: Two-sided 95 % standard-normal quantile.
Z_95: float = 1.959963984540054


def world_intervals(episodes: pd.DataFrame, seed: int = SEED, n_resamples: int = N_RESAMPLES,
                    confidence: float = CONFIDENCE) -> dict[str, Interval]:
    """figure -> (low, high) for each of FIGURES over the episodes' worlds (see module doc). `episodes` needs
    world_set, world_id and outcome columns, and barn_score and sim_time for those figures (else NaN)."""
    per_world = _per_world(episodes)
    count, success = per_world["n"].to_numpy(), per_world["success"].to_numpy()
    ratios: dict[str, Callable[[np.ndarray], np.ndarray]] = {
        "success_rate": _ratio(success, count),
        "collision_rate": _ratio(per_world["collision"].to_numpy(), count),
        "timeout_rate": _ratio(per_world["timeout"].to_numpy(), count),
        "mean_barn_score": _mean(per_world["barn"].to_numpy()),
        "mean_sim_time_success": _ratio(per_world["time_sum"].to_numpy(), success),
    }
    return {name: _interval(len(per_world), statistic, seed, n_resamples, confidence)
            for name, statistic in ratios.items()}


def paired_intervals(differences: pd.DataFrame, columns: list[str], seed: int = SEED,
                     n_resamples: int = N_RESAMPLES, confidence: float = CONFIDENCE) -> dict[str, Interval]:
    """column -> (low, high) of the mean of each of `columns` over the rows of `differences` (one row per
    paired episode, NaN rows of a column left out of it), resampling worlds (world_set, world_id) with all
    their rows."""
    out: dict[str, Interval] = {}
    keys = differences[WORLD].apply(tuple, axis=1) if len(differences) else pd.Series([], dtype=object)
    for column in columns:
        values = pd.to_numeric(differences[column], errors="coerce")
        valid = values.notna()
        grouped = values[valid].groupby(keys[valid])
        sums, counts = grouped.sum().to_numpy(), grouped.size().to_numpy().astype(float)
        out[column] = _interval(len(sums), _ratio(sums, counts), seed, n_resamples, confidence)
    return out


def ratio_interval(rows: pd.DataFrame, numerator: str, denominator: str, seed: int = SEED,
                   n_resamples: int = N_RESAMPLES, confidence: float = CONFIDENCE) -> Interval:
    """(low, high) of sum(numerator) / sum(denominator) over the rows (a time ratio of paired successes),
    resampling worlds (world_set, world_id) with all their rows."""
    if rows.empty:
        return (math.nan, math.nan)
    keys = rows[WORLD].apply(tuple, axis=1)
    top = pd.to_numeric(rows[numerator], errors="coerce").groupby(keys).sum().to_numpy()
    bottom = pd.to_numeric(rows[denominator], errors="coerce").groupby(keys).sum().to_numpy()
    return _interval(len(top), _ratio(top, bottom), seed, n_resamples, confidence)


def _column(episodes: pd.DataFrame, name: str) -> pd.Series:
    """A numeric column, all NaN where the frame lacks it (hand-built frames of tests and scripts)."""
    if name not in episodes:
        return pd.Series(np.nan, index=episodes.index)
    return pd.to_numeric(episodes[name], errors="coerce")


def _per_world(episodes: pd.DataFrame) -> pd.DataFrame:
    outcome = episodes["outcome"].astype(str)
    success = outcome == Outcome.success
    frame = pd.DataFrame({
        "world_set": episodes["world_set"].astype(str).to_numpy(),
        "world_id": episodes["world_id"].astype(int).to_numpy(),
        "success": success.to_numpy(), "collision": (outcome == Outcome.collision).to_numpy(),
        "timeout": (outcome == Outcome.timeout).to_numpy(),
        "barn": _column(episodes, "barn_score").to_numpy(),
        "time": np.where(success, _column(episodes, "sim_time"), 0.0),
    })
    grouped = frame.groupby(WORLD, sort=True)
    return pd.DataFrame({"n": grouped.size(), "success": grouped["success"].sum(),
                         "collision": grouped["collision"].sum(), "timeout": grouped["timeout"].sum(),
                         "barn": grouped["barn"].mean(), "time_sum": grouped["time"].sum()}).reset_index()


def _ratio(numerator: np.ndarray, denominator: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    """sum(numerator) / sum(denominator) over the resampled worlds (indices, any leading batch axes)."""
    num, den = np.asarray(numerator, dtype=float), np.asarray(denominator, dtype=float)

    def statistic(index: np.ndarray, axis: int = -1) -> np.ndarray:
        idx = index.astype(int)
        bottom = den[idx].sum(axis=axis)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(bottom > 0, num[idx].sum(axis=axis) / np.where(bottom > 0, bottom, 1.0), np.nan)

    return statistic


def _mean(values: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    """The mean of the per-world values over the resampled worlds, worlds without a value left out."""
    vals = np.asarray(values, dtype=float)
    present = np.isfinite(vals)
    return _ratio(np.where(present, vals, 0.0), present.astype(float))


def _interval(n_worlds: int, statistic: Callable[[np.ndarray], np.ndarray], seed: int, n_resamples: int,
              confidence: float) -> Interval:
    """The percentile bootstrap interval of `statistic` over `n_worlds` world indices; NaN bounds where the
    figure is undefined on the sample itself or there are fewer than two worlds."""
    index = np.arange(n_worlds, dtype=float)
    if n_worlds < 2 or not math.isfinite(float(statistic(index))):
        return (math.nan, math.nan)
    with warnings.catch_warnings():
        # scipy warns when every resample gives the same value (0 collisions in every world): the zero-width
        # interval is the answer (module doc), and resamples where the figure is undefined give NaN bounds.
        warnings.simplefilter("ignore", stats.DegenerateDataWarning)
        result = stats.bootstrap((index,), statistic, n_resamples=n_resamples, vectorized=True,
                                 method="percentile", confidence_level=confidence, rng=np.random.default_rng(seed))
    low, high = float(result.confidence_interval.low), float(result.confidence_interval.high)
    return (low, high)


def interval_columns(episodes: pd.DataFrame, seed: int = SEED) -> dict[str, float]:
    """world_intervals as flat columns: <figure>_world_low, <figure>_world_high for each of FIGURES (NaN bounds
    for an empty set)."""
    bounds = world_intervals(episodes, seed) if len(episodes) else dict.fromkeys(FIGURES, (math.nan, math.nan))
    return {f"{name}_world_{side}": value for name, (low, high) in bounds.items()
            for side, value in (("low", low), ("high", high))}


def json_interval(low: object, high: object) -> list[float] | None:
    """An interval as JSON's [low, high], None where a bound is missing or NaN (an undefined interval)."""
    bounds = [None if v is None else float(v) for v in (low, high)]  # type: ignore[arg-type]
    return None if any(v is None or math.isnan(v) for v in bounds) else bounds  # type: ignore[return-value]


#: The flat columns interval_columns gives, in order.
INTERVAL_COLUMNS: list[str] = [f"{name}_world_{side}" for name in FIGURES for side in ("low", "high")]


def wilson_interval(successes: int, n: int, z: float = Z_95) -> Interval:
    """Wilson score interval (lower, upper) of a binomial proportion successes / n; (nan, nan) for n = 0.

    Unlike the normal (Wald) interval it stays inside [0, 1] and does not collapse to zero width at 0 or n
    successes, which matters here: rows such as the paper's MPC SAC (0.98) sit next to 1.
    """
    if n <= 0:
        return (math.nan, math.nan)
    if not 0 <= successes <= n:
        raise ValueError(f"successes must be in [0, n={n}], got {successes}")
    p = successes / n
    z2 = z * z
    denominator = 1.0 + z2 / n
    centre = (p + z2 / (2.0 * n)) / denominator
    half = z / denominator * math.sqrt(p * (1.0 - p) / n + z2 / (4.0 * n * n))
    # The exact bounds are 0 at successes = 0 and 1 at successes = n; centre -/+ half only reaches them up to
    # round-off (2.8e-17 at 0 of 12), which would put the bound on the wrong side of the estimate.
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == n else min(1.0, centre + half)
    return (low, high)
