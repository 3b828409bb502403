"""The hand schedule (control.alpha.ContactTimeSchedule, `--cbf schedule`): alpha between its near and far
values, geometric in what the robot senses, read from the paper's state as the episode loop passes it."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from cbfsac_cli.config import load_config
from cbfsac_cli.control.alpha import ContactTimeSchedule
from cbfsac_cli.runtime import params


def _state(v: float, d_o: float, h: float) -> np.ndarray:
    """s = [theta v a omega d_o gamma_d rho alpha h]."""
    return np.array([0.0, v, 0.0, 0.0, d_o, 0.0, 0.5, 1.0, h])


def test_on_h_the_schedule_is_cautious_wherever_the_margin_is_thin_whatever_the_speed() -> None:
    schedule = ContactTimeSchedule(0.5, 2.5, 1.0, 0.3, on="h", h_far=0.5)
    assert schedule.alpha(_state(0.05, 0.35, 0.0), 0.1) == pytest.approx(0.5)  # creeping at a gap's mouth
    assert schedule.alpha(_state(2.0, 3.0, 0.5), 0.1) == pytest.approx(2.5)
    assert schedule.alpha(_state(2.0, 3.0, 0.25), 0.1) == pytest.approx(math.sqrt(0.5 * 2.5))  # geometric
    assert schedule.alpha(_state(0.0, 0.2, -0.03), 0.1) == pytest.approx(0.5)  # outside C: the near value


def test_on_contact_time_a_slow_robot_gets_the_far_alpha_near_an_obstacle() -> None:
    """What the h input fixes: tau = (d_o - r) / v is long for a robot creeping at 0.05 m/s 0.1 m from a gap."""
    schedule = ContactTimeSchedule(0.5, 2.5, 1.0, 0.3, on="contact_time")
    assert schedule.alpha(_state(0.05, 0.4, 0.1), 0.1) == pytest.approx(2.5)
    assert schedule.alpha(_state(2.0, 0.4, 0.1), 0.1) == pytest.approx(0.5 * 5 ** 0.05)


@given(h=st.floats(-1.0, 5.0), v=st.floats(0.0, 2.0), d_o=st.floats(0.0, 3.0))
def test_the_schedule_stays_between_its_alphas_and_rises_with_h(h: float, v: float, d_o: float) -> None:
    schedule = ContactTimeSchedule(0.25, 2.5, 1.0, 0.3, on="h", h_far=0.5)
    alpha = schedule.alpha(_state(v, d_o, h), 0.1)
    assert 0.25 - 1e-12 <= alpha <= 2.5 + 1e-12
    assert schedule.alpha(_state(v, d_o, h + 0.05), 0.1) >= alpha


def test_the_config_picks_the_schedules_input() -> None:
    cfg = load_config(overrides=["zcbf.pd.schedule_on=h", "zcbf.pd.schedule_h_far=0.4"])
    schedule = params.contact_time_schedule(cfg, "pd")
    assert (schedule.on, schedule.h_far, schedule.r_v) == ("h", 0.4, cfg.barrier_radius)
    with pytest.raises(ValueError, match="unknown schedule input 'speed'"):
        ContactTimeSchedule(0.5, 2.5, 1.0, 0.3, on="speed")
