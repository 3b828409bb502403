"""The commands in flight: the state a command chosen now starts from when it reaches the wheels."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from cbfsac_cli.control.latency import CommandsInFlight
from cbfsac_cli.control.unicycle import arcs

DT = 0.1  # s, the control period
A_MAX = 3.0  # m/s^2


def test_without_latency_the_arrival_state_is_the_estimate() -> None:
    flight = CommandsInFlight(0.0, DT, A_MAX)
    flight.send(0.0, 2.0, 1.0)
    x = np.array([1.0, 2.0, 0.3, 1.5])
    out = flight.arrival(x, 0.1)
    assert np.array_equal(out, x) and out is not x


def test_nothing_in_flight_holds_the_robot_at_rest_and_brakes_a_moving_one() -> None:
    flight = CommandsInFlight(0.1, DT, A_MAX)
    assert np.allclose(flight.arrival(np.zeros(4), 0.0), np.zeros(4))
    moving = flight.arrival(np.array([0.0, 0.0, 0.0, 1.0]), 0.0)  # the drive's zero command: braking at a_max
    assert math.isclose(moving[3], 1.0 - A_MAX * 0.1, abs_tol=1e-9)
    assert math.isclose(moving[0], 1.0 * 0.1 - 0.5 * A_MAX * 0.01, abs_tol=1e-9)


@settings(max_examples=40, deadline=None)
@given(v=st.floats(0.0, 2.0), omega=st.floats(-1.8, 1.8), theta=st.floats(-math.pi, math.pi))
def test_one_period_in_flight_at_constant_speed_is_the_unicycle_arc(v: float, omega: float, theta: float) -> None:
    """L = one period: the previous command alone is at the wheels until the new one arrives; at the speed it
    asks for, the prediction is the unicycle's arc (control/unicycle.py arcs) to 1 mm."""
    flight = CommandsInFlight(DT, DT, A_MAX)
    flight.send(-DT, v, omega)  # sent in the previous cycle
    x = np.array([0.5, -1.0, theta, v])
    arc = arcs(x, v, omega, 1, DT)[0]
    out = flight.arrival(x, 0.0)
    assert np.hypot(*(out[:2] - arc[:2])) < 1e-3
    assert math.isclose(math.remainder(out[2] - arc[2], 2 * math.pi), 0.0, abs_tol=1e-9)


def test_a_latency_of_one_and_a_half_periods_runs_two_commands_in_order() -> None:
    """L = 0.15 s: over [t, t + L] the command sent at t - 0.2 acts for 0.05 s, then the one sent at t - 0.1."""
    flight = CommandsInFlight(0.15, DT, A_MAX)
    flight.send(-0.2, 1.0, 0.0)
    flight.send(-0.1, 1.0, 1.0)
    out = flight.arrival(np.array([0.0, 0.0, 0.0, 1.0]), 0.0)
    assert math.isclose(out[2], 1.0 * 0.1, abs_tol=1e-9)  # turning only in the last 0.1 s
    assert math.isclose(out[3], 1.0, abs_tol=1e-12)
    assert math.isclose(float(np.hypot(out[0], out[1])), 0.15, rel_tol=1e-3)  # 0.15 s at 1 m/s along an arc


def test_the_speed_moves_toward_the_command_at_a_max_as_the_simulated_drive_assumes() -> None:
    """The drive's speed command builds on v + clip(v_sent - v, +-a_max L) (sim/env.py _speed_at_arrival)."""
    flight = CommandsInFlight(DT, DT, A_MAX)
    for v, v_sent in ((0.0, 2.0), (2.0, 0.0), (1.0, 1.1)):
        flight.reset()
        flight.send(-DT, v_sent, 0.0)
        out = flight.arrival(np.array([0.0, 0.0, 0.0, v]), 0.0)
        assert math.isclose(out[3], v + min(max(v_sent - v, -A_MAX * DT), A_MAX * DT), abs_tol=1e-9)
