"""The two BARN scores: today's clip at 2 OT (at most 0.5) and the 2022-2023 clip at 4 OT (at most 0.25), per
episode and as Table I and the eval summary average them (per world first)."""

from __future__ import annotations

import numpy as np
import pytest
from test_report_tables import episodes

from cbfsac_cli.geometry import barn
from cbfsac_cli.report import tables
from cbfsac_cli.runtime.execution.evaluate import summarise


@pytest.mark.parametrize("t", [5.0, 10.0, 20.0, 39.9, 40.0, 55.0, 80.0, 95.0])
def test_rescoring_todays_score_gives_the_4_ot_score(t: float) -> None:
    ot = 10.0
    today = barn.barn_score(True, t, ot)
    assert barn.rescore(today) == pytest.approx(barn.barn_score(True, t, ot, fastest=barn.FASTEST_OT_2022))
    assert barn.barn_score(True, t, ot, fastest=4.0) <= 0.25 and barn.barn_score(False, t, ot, fastest=4.0) == 0.0


def test_table_one_and_the_summary_average_the_4_ot_score_per_world_first() -> None:
    # world 0: scores 0.5 and 0.1 -> 4 OT 0.25 and 0.1; world 1: a failure
    frame = episodes([("dwa", "none", 0, "success", 0.5), ("dwa", "none", 0, "success", 0.1),
                      ("dwa", "none", 1, "timeout", 0.0)])
    row = tables.table_one(frame).iloc[0]
    assert row["mean_barn_score"] == pytest.approx((0.3 + 0.0) / 2)
    assert row["mean_barn_score_4ot"] == pytest.approx((0.175 + 0.0) / 2)
    worlds = tables.per_world(frame)
    np.testing.assert_allclose(worlds["mean_barn_score_4ot"], [0.175, 0.0])
    frame["sim_time"] = [20.0, 80.0, 100.0]
    summary = summarise(frame)
    assert summary["mean_barn_score_4ot"] == pytest.approx(0.0875)
    assert summary["mean_barn_score"] == pytest.approx(0.15)
