"""Report tables: the Wilson interval against published values, Table I / per-world / difference arithmetic,
the choice of the example episode and the events marked on its alpha(t), h(t) plot."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from hypothesis import given
from hypothesis import strategies as st

from cbfsac_cli.report import intervals, tables

# Newcombe, "Two-sided confidence intervals for the single proportion", Stat. Med. 17 (1998), Table I,
# method 3 (Wilson score, no continuity correction), plus the closed forms at 0 and n successes.
NEWCOMBE = [
    (81, 263, 0.2553, 0.3662),
    (15, 148, 0.0624, 0.1605),
    (0, 20, 0.0, 0.1611),
    (1, 29, 0.0061, 0.1718),
]


@pytest.mark.parametrize(("k", "n", "low", "high"), NEWCOMBE)
def test_wilson_matches_newcombe(k: int, n: int, low: float, high: float) -> None:
    got = intervals.wilson_interval(k, n)
    assert got == pytest.approx((low, high), abs=5e-5)


def test_wilson_closed_forms_at_the_ends_and_empty() -> None:
    z2 = intervals.Z_95**2
    assert intervals.wilson_interval(0, 10) == pytest.approx((0.0, z2 / (10 + z2)))
    assert intervals.wilson_interval(10, 10) == pytest.approx((10 / (10 + z2), 1.0))
    assert all(math.isnan(v) for v in intervals.wilson_interval(0, 0))
    with pytest.raises(ValueError):
        intervals.wilson_interval(11, 10)


@given(st.integers(1, 2000).flatmap(lambda n: st.tuples(st.integers(0, n), st.just(n))))
def test_wilson_contains_the_estimate_and_is_symmetric(kn: tuple[int, int]) -> None:
    k, n = kn
    low, high = intervals.wilson_interval(k, n)
    assert 0.0 <= low <= k / n <= high <= 1.0
    mirrored = intervals.wilson_interval(n - k, n)
    assert mirrored == pytest.approx((1.0 - high, 1.0 - low), abs=1e-12)
    # More data at the same proportion narrows the interval.
    low4, high4 = intervals.wilson_interval(4 * k, 4 * n)
    assert high4 - low4 < high - low


def episodes(rows: list[tuple]) -> pd.DataFrame:
    """A frame like episodes_frame from (controller, cbf_mode, world_id, outcome, barn_score[, run_id, robot])."""
    records = []
    for i, row in enumerate(rows, start=1):
        controller, mode, world, outcome, score, *rest = row
        run_id = rest[0] if rest else 1
        robot = rest[1] if len(rest) > 1 else None
        records.append({"id": i, "run_id": run_id, "world_set": "own", "world_id": world, "controller": controller,
                        "cbf_mode": mode, "robot": robot, "trial": i % 3, "outcome": outcome, "barn_score": score,
                        "min_clearance": 0.1 * i, "wall_time": float(i), "solve_ms_median": 0.5})
    return pd.DataFrame(records)


def test_table_one_counts_rates_and_barn_mean_per_world_first() -> None:
    frame = episodes([
        ("mpc", "sac", 0, "success", 0.4),
        ("mpc", "sac", 1, "collision", 0.0, 2),
        ("mpc", "sac", 1, "timeout", 0.0, 2),
        ("mpc", "sac", 1, "collision", 0.0),
        ("dwa", "none", 0, "success", 0.3),
        ("mpc", "sac", 0, "success", 0.25, 1, "spot"),
    ])
    table = tables.table_one(frame).set_index("label")
    assert list(table.index) == ["MPC SAC", "MPC SAC (spot)", "DWA"]  # the order eval --matrix runs and prints
    sac = table.loc["MPC SAC"]
    assert (sac["episodes"], sac["worlds"], sac["successes"]) == (4, 2, 1)
    assert sac["success_rate"] == 0.25
    assert sac["collision_rate"] == 0.5 and sac["timeout_rate"] == 0.25
    # per world: 0.4 and 0.0 -> 0.2; pooling all four episodes would give 0.1
    assert sac["mean_barn_score"] == pytest.approx(0.2)
    assert (sac["ci_low"], sac["ci_high"]) == pytest.approx(intervals.wilson_interval(1, 4))
    assert sac["paper_success_rate"] == 0.98 and sac["runs"] == "1, 2"
    assert math.isnan(table.loc["MPC SAC (spot)", "paper_success_rate"])


def test_missing_rows_name_the_command_that_fills_them() -> None:
    table = tables.table_one(episodes([("mpc", "const", 0, "success", 0.3)]))
    hints = dict(tables.missing_rows(table))
    assert "MPC const alpha" not in hints
    # a SAC row needs a policy first: the hint runs the command that trains one, then the eval
    assert hints["MPC SAC"].startswith("cbfsac collect --controller mpc && cbfsac eval --controller mpc --cbf sac")
    assert hints["DWA"].startswith("cbfsac eval --controller dwa --worlds")
    assert "--robot spot" in hints["MPC SAC (spot)"]


def test_per_world_and_success_differences() -> None:
    frame = episodes([
        ("mpc", "sac", 0, "success", 0.4), ("mpc", "sac", 0, "success", 0.4),
        ("mpc", "const", 0, "success", 0.4), ("mpc", "const", 0, "collision", 0.0),
        ("mpc", "sac", 1, "success", 0.4), ("mpc", "const", 1, "success", 0.4),  # equal: left out
        ("mpc", "sac", 2, "collision", 0.0),  # no const episode on world 2: left out
        ("pd", "sac", 0, "timeout", 0.0), ("pd", "const", 0, "success", 0.2),
    ])
    worlds = tables.per_world(frame)
    row = worlds[(worlds["label"] == "MPC const alpha") & (worlds["world_id"] == 0)].iloc[0]
    assert (row["episodes"], row["successes"], row["success_rate"], row["collision_rate"]) == (2, 1, 0.5, 0.5)
    assert row["min_clearance"] == pytest.approx(0.3)
    diffs = tables.success_differences(worlds)
    assert list(zip(diffs["controller"], diffs["world_id"], diffs["difference"], strict=True)) == [
        ("mpc", 0, 0.5), ("pd", 0, -1.0)]
    assert len(tables.success_differences(worlds, nonzero_only=False)) == 3


def test_representative_prefers_sac_success_on_the_hardest_world_then_const() -> None:
    frame = episodes([
        ("mpc", "sac", 0, "success", 0.4),      # id 1: easy world (const succeeds there)
        ("mpc", "const", 0, "success", 0.4),    # id 2
        ("mpc", "sac", 1, "success", 0.3),      # id 3: const failed on world 1 -> preferred
        ("mpc", "const", 1, "collision", 0.0),  # id 4
        ("mpc", "sac", 1, "collision", 0.0),    # id 5: a failure ranks after successes
        ("pd", "sac", 1, "success", 0.3),       # id 6: PD after MPC
    ])
    ranked = tables.representative_candidates(frame)
    assert ranked[:4] == [3, 1, 5, 6]
    assert set(ranked[4:]) == {2, 4}  # const episodes are the fall-back
    assert tables.representative_candidates(frame[frame["cbf_mode"] == "const"])[0] == 2
    assert tables.companion_candidates(frame, 3) == [4]
    assert tables.representative_candidates(episodes([("dwa", "none", 0, "success", 0.3)])) == []


def test_trace_events_closest_approach_and_narrow_gaps() -> None:
    t = np.arange(10) * 0.1
    d_o = np.array([1.0, 0.42, 0.40, 1.0, 1.0, 0.35, np.nan, 0.9, 0.43, 0.2])
    events = tables.trace_events(t, d_o, r_v=0.333)  # narrow below 0.433 m
    assert events.closest == 9 and events.closest_d == pytest.approx(0.2)
    assert events.closest_t == pytest.approx(0.9)
    assert np.array(events.gaps) == pytest.approx(np.array([(0.1, 0.2), (0.5, 0.5), (0.8, 0.9)]))
    assert tables.trace_events(np.array([]), np.array([]), 0.333).closest is None


def test_wall_and_solve_time_tables() -> None:
    walls = tables.wall_times(episodes([("pd", "const", 0, "success", 0.3), ("pd", "const", 1, "success", 0.3)]))
    assert walls.iloc[0]["label"] == "PD const alpha" and walls.iloc[0]["wall_s_mean"] == 1.5
    solve = tables.solve_times({"PD SAC": np.array([1.0, 2.0, np.nan, 3.0]), "DWA": np.array([np.nan])})
    assert list(solve["label"]) == ["PD SAC"]
    assert (solve.iloc[0]["cycles"], solve.iloc[0]["solve_ms_median"], solve.iloc[0]["solve_ms_max"]) == (3, 2.0, 3.0)
