"""The hand schedule (control.alpha.HandSchedule, `--cbf schedule`): alpha between its near and far
values, geometric in what the robot senses, read from the paper's state as the episode loop passes it."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from cbfsac_cli.config import load_config
from cbfsac_cli.control.alpha import HandSchedule
from cbfsac_cli.runtime import params
from cbfsac_cli.runtime.episode.alpha_sources import ScheduledAlpha
from cbfsac_cli.runtime.episode.cycle import PolicyState


def _state(v: float, d_o: float, h: float) -> PolicyState:
    return PolicyState(theta=0.0, v=v, a=0.0, omega=0.0, d_o=d_o, gamma_d=0.0, rho=0.5, alpha=1.0, h=h)


def _alpha(schedule: HandSchedule, s: PolicyState) -> float:
    """alpha as the episode loop gets it from the schedule (runtime.episode.alpha_sources.ScheduledAlpha)."""
    decision = ScheduledAlpha(schedule).decide(s, 0.1)
    assert decision.alpha == decision.alpha_unclipped
    return float(decision.alpha)


def test_on_h_the_schedule_is_cautious_wherever_the_margin_is_thin_whatever_the_speed() -> None:
    schedule = HandSchedule(0.5, 2.5, 1.0, 0.3, on="h", h_far=0.5)
    assert _alpha(schedule, _state(0.05, 0.35, 0.0)) == pytest.approx(0.5)  # creeping at a gap's mouth
    assert _alpha(schedule, _state(2.0, 3.0, 0.5)) == pytest.approx(2.5)
    assert _alpha(schedule, _state(2.0, 3.0, 0.25)) == pytest.approx(math.sqrt(0.5 * 2.5))  # geometric
    assert _alpha(schedule, _state(0.0, 0.2, -0.03)) == pytest.approx(0.5)  # outside C: the near value


def test_on_contact_time_a_slow_robot_gets_the_far_alpha_near_an_obstacle() -> None:
    """What the h input fixes: tau = (d_o - r) / v is long for a robot creeping at 0.05 m/s 0.1 m from a gap."""
    schedule = HandSchedule(0.5, 2.5, 1.0, 0.3, on="contact_time", h_far=1.0)
    assert _alpha(schedule, _state(0.05, 0.4, 0.1)) == pytest.approx(2.5)
    assert _alpha(schedule, _state(2.0, 0.4, 0.1)) == pytest.approx(0.5 * 5 ** 0.05)


@given(h=st.floats(-1.0, 5.0), v=st.floats(0.0, 2.0), d_o=st.floats(0.0, 3.0))
def test_the_schedule_stays_between_its_alphas_and_rises_with_h(h: float, v: float, d_o: float) -> None:
    schedule = HandSchedule(0.25, 2.5, 1.0, 0.3, on="h", h_far=0.5)
    alpha = _alpha(schedule, _state(v, d_o, h))
    assert 0.25 - 1e-12 <= alpha <= 2.5 + 1e-12
    assert _alpha(schedule, _state(v, d_o, h + 0.05)) >= alpha


def test_the_config_picks_the_schedules_input() -> None:
    cfg = load_config(overrides=["zcbf.pd.schedule_on=h", "zcbf.pd.schedule_h_far=0.4"])
    schedule = params.hand_schedule(cfg, "pd")
    assert (schedule.on, schedule.h_far, schedule.r_v) == ("h", 0.4, cfg.barrier_radius)
    with pytest.raises(ValueError, match="unknown schedule input 'speed'"):
        HandSchedule(0.5, 2.5, 1.0, 0.3, on="speed", h_far=1.0)
