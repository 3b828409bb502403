"""The 95 % intervals over worlds: seeded, wider than an episode-level interval when a world's trials agree, each
figure computed as the tables compute it, and the paired form."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
from hypothesis import given, settings
from hypothesis import strategies as st

from cbfsac_cli.report import intervals


def _episodes(rng: np.random.Generator, worlds: int, trials: int, repeat: bool) -> pd.DataFrame:
    """Episodes of `worlds` worlds x `trials`: with repeat, every trial of a world has its world's outcome."""
    rows = []
    for w in range(worlds):
        p = rng.uniform(0.2, 0.95)
        first = rng.random() < p
        for t in range(trials):
            ok = first if repeat else rng.random() < p
            rows.append({"world_set": "own", "world_id": w, "trial": t, "seed": 100 * w + t,
                         "outcome": "success" if ok else ("collision" if t % 2 else "timeout"),
                         "barn_score": rng.uniform(0.2, 0.5) if ok else 0.0, "sim_time": rng.uniform(8.0, 30.0)})
    return pd.DataFrame(rows)


def test_the_bootstrap_is_seeded() -> None:
    frame = _episodes(np.random.default_rng(0), 30, 3, repeat=False)
    assert intervals.world_intervals(frame, seed=5) == intervals.world_intervals(frame, seed=5)
    assert intervals.world_intervals(frame, seed=5) != intervals.world_intervals(frame, seed=6)
    assert intervals.world_intervals(frame) == intervals.world_intervals(frame, seed=intervals.SEED)


def test_a_world_clustered_interval_is_wider_than_an_episode_one_when_trials_repeat() -> None:
    frame = _episodes(np.random.default_rng(1), 40, 5, repeat=True)
    low, high = intervals.world_intervals(frame)["success_rate"]
    as_worlds = frame.assign(world_id=np.arange(len(frame)))  # every episode its own "world": independent draws
    ep_low, ep_high = intervals.world_intervals(as_worlds)["success_rate"]
    w_low, w_high = intervals.wilson_interval(int((frame["outcome"] == "success").sum()), len(frame))
    assert high - low > 1.5 * (ep_high - ep_low)
    assert high - low > 1.5 * (w_high - w_low)


def test_each_figure_is_resampled_as_the_tables_compute_it() -> None:
    # Two worlds: every resample is (a, a), (a, b) or (b, b), so each bound is one of three known values.
    frame = pd.DataFrame({"world_set": "own", "world_id": [1, 1, 1, 1, 2, 2],
                          "outcome": ["success", "success", "success", "collision", "timeout", "success"],
                          "barn_score": [0.4, 0.4, 0.2, 0.0, 0.0, 0.3],
                          "sim_time": [10.0, 10.0, 20.0, 5.0, 100.0, 30.0]})
    got = intervals.world_intervals(frame)
    assert got["success_rate"] == (0.5, 0.75)  # world 2 twice: 1 / 2; world 1 twice: 6 / 8
    assert got["collision_rate"] == (0.0, 0.25)
    assert got["timeout_rate"] == (0.0, 0.5)
    per_world_barn = (0.25, 0.15)  # BARN's mean per world first
    assert got["mean_barn_score"] == (min(per_world_barn), max(per_world_barn))
    assert got["mean_sim_time_success"] == (np.mean([10.0, 10.0, 20.0]), 30.0)


def test_one_world_or_no_success_gives_no_interval() -> None:
    one = pd.DataFrame({"world_set": "own", "world_id": [3, 3], "outcome": ["success", "collision"],
                        "barn_score": [0.3, 0.0], "sim_time": [9.0, 4.0]})
    assert all(math.isnan(v) for bounds in intervals.world_intervals(one).values() for v in bounds)
    none = pd.DataFrame({"world_set": "own", "world_id": [1, 2], "outcome": ["collision", "timeout"],
                         "barn_score": [0.0, 0.0], "sim_time": [4.0, 100.0]})
    assert all(math.isnan(v) for v in intervals.world_intervals(none)["mean_sim_time_success"])
    assert intervals.world_intervals(none)["success_rate"] == (0.0, 0.0)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 1000), worlds=st.integers(2, 25), trials=st.integers(1, 4))
def test_the_interval_holds_the_estimate(seed: int, worlds: int, trials: int) -> None:
    frame = _episodes(np.random.default_rng(seed), worlds, trials, repeat=bool(seed % 2))
    got = intervals.world_intervals(frame, n_resamples=500)
    rate = float((frame["outcome"] == "success").mean())
    assert got["success_rate"][0] - 1e-12 <= rate <= got["success_rate"][1] + 1e-12
    assert 0.0 <= got["collision_rate"][0] <= got["collision_rate"][1] <= 1.0


def test_paired_intervals_resample_worlds_with_all_their_pairs() -> None:
    # World 1's two pairs differ by +1, world 2's by 0: a resample of worlds gives 0, 0.5 or 1.
    diffs = pd.DataFrame({"world_set": "own", "world_id": [1, 1, 2, 2], "success": [1.0, 1.0, 0.0, 0.0],
                          "time_ratio": [np.nan, 2.0, np.nan, np.nan]})
    got = intervals.paired_intervals(diffs, ["success", "time_ratio"])
    assert got["success"] == (0.0, 1.0)
    assert all(math.isnan(v) for v in got["time_ratio"])  # one world holds a value: nothing to resample
