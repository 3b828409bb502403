"""State vector s_t and its normalisation (rl/state.py)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import FrozenInstanceError

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from cbfsac_cli.rl.state import (
    STATE_DIM,
    STATE_FIELDS,
    StateNormalisation,
    build_state,
    normalise_state,
    wrap_angle,
)

NORM = StateNormalisation(v_max=2.0, a_max=3.0, omega_max=2.0, d_max=5.0, alpha_min=0.025, alpha_max=0.5,
                          h_scale=1.0, relative_bearing=False)


def test_fields_follow_the_paper_order() -> None:
    assert STATE_FIELDS == ("theta", "v", "a", "omega", "d_o", "gamma_d", "rho", "alpha", "h")
    assert STATE_DIM == 9


def test_build_state_hand_computed() -> None:
    s = build_state(theta=0.5, v=1.2, a=-0.3, omega=0.7, d_o=1.5, grad_d_o=np.array([0.0, -1.0]),
                    rho=0.25, alpha=0.4, h=0.8)
    expected = [0.5, 1.2, -0.3, 0.7, 1.5, -math.pi / 2, 0.25, 0.4, 0.8]
    assert s.shape == (9,) and s.dtype == np.float64
    np.testing.assert_allclose(s, expected)


def test_gamma_d_is_atan2_of_dy_dx_not_dx_dy() -> None:
    # gradient pointing +x with a small +y part: heading to the obstacle gradient ~ +0.1 rad, not ~ pi/2
    s = build_state(0.0, 0.0, 0.0, 0.0, 1.0, np.array([1.0, 0.1]), 0.0, 0.1, 0.1)
    assert s[STATE_FIELDS.index("gamma_d")] == pytest.approx(math.atan2(0.1, 1.0))


def test_theta_is_wrapped() -> None:
    s = build_state(3 * math.pi / 2, 0.0, 0.0, 0.0, 1.0, np.array([1.0, 0.0]), 0.0, 0.1, 0.1)
    assert s[0] == pytest.approx(-math.pi / 2)
    assert wrap_angle(math.pi) == pytest.approx(-math.pi)


def test_build_state_rejects_nan() -> None:
    with pytest.raises(ValueError, match="non-finite"):
        build_state(0.0, float("nan"), 0.0, 0.0, 1.0, np.array([1.0, 0.0]), 0.0, 0.1, 0.1)


def test_normalisation_hand_computed() -> None:
    s = np.array([math.pi / 2, 1.0, -6.0, 0.5, 7.0, -math.pi, 0.75, 0.025, 1.0])
    z = normalise_state(s, NORM)
    expected = [0.5, 0.5, -1.0, 0.25, 1.0, -1.0, 0.5, -1.0, math.tanh(1.0)]
    np.testing.assert_allclose(z, expected, atol=1e-6)


def test_normalisation_bounds_and_batches() -> None:
    rng = np.random.default_rng(0)
    s = rng.normal(scale=50.0, size=(100, 9))
    z = normalise_state(s, NORM)
    assert z.shape == (100, 9) and z.dtype == np.float32
    assert np.all(np.abs(z) <= 1.0 + 1e-6)  # float32 rounding at the bounds
    # d_o at 0 m -> -1, at d_max/2 -> 0; alpha at alpha_max -> +1; h negative stays negative
    z0 = normalise_state(np.array([0, 0, 0, 0, 0.0, 0, 0, 0.5, -0.5]), NORM)
    assert z0[4] == pytest.approx(-1.0) and z0[7] == pytest.approx(1.0) and z0[8] < 0


def test_normalisation_round_trips_as_dict_and_is_frozen() -> None:
    assert StateNormalisation.from_dict(NORM.to_dict()) == NORM
    with pytest.raises(FrozenInstanceError):
        NORM.v_max = 3.0  # type: ignore[misc]


def test_normalisation_validates() -> None:
    with pytest.raises(ValueError, match="v_max"):
        StateNormalisation(0.0, 3.0, 2.0, 5.0, 0.025, 0.5, 1.0, False)
    with pytest.raises(ValueError, match="alpha_max"):
        StateNormalisation(2.0, 3.0, 2.0, 5.0, 0.5, 0.5, 1.0, False)


@given(theta=st.floats(-math.pi, math.pi), gamma_d=st.floats(-math.pi, math.pi))
def test_relative_bearing_is_the_obstacle_seen_from_the_heading(theta: float, gamma_d: float) -> None:
    """With relative_bearing the networks see wrap(gamma_d - theta) / pi where gamma_d was: the same input for
    the same obstacle relative to the robot at any absolute heading; every other entry is the paper's."""
    bearing = wrap_angle(gamma_d - theta)
    assume(abs(bearing) < math.pi - 1e-3)  # off the wrap point, where -pi and pi are one direction
    relative = dataclasses.replace(NORM, relative_bearing=True)
    s = np.array([theta, 1.0, 0.5, 0.2, 1.0, gamma_d, 0.3, 0.2, 0.4])
    z, z_paper = normalise_state(s, relative), normalise_state(s, NORM)
    assert float(z[5]) == pytest.approx(bearing / math.pi, abs=1e-5)
    others = [k for k in range(STATE_DIM) if k != 5]
    np.testing.assert_allclose(z[others], z_paper[others], atol=1e-6)
    turned = s.copy()
    turned[0], turned[5] = wrap_angle(theta + 1.0), wrap_angle(gamma_d + 1.0)  # the whole scene rotated
    assert float(normalise_state(turned, relative)[5]) == pytest.approx(float(z[5]), abs=1e-5)


def test_normalisation_of_an_older_checkpoint_reads_the_papers_bearing() -> None:
    """A checkpoint written before relative_bearing existed has no such key: it must load as gamma_d itself,
    the input its networks were trained on."""
    old = {k: v for k, v in NORM.to_dict().items() if k != "relative_bearing"}
    assert StateNormalisation.from_dict(old).relative_bearing is False
    new = dataclasses.replace(NORM, relative_bearing=True)
    assert StateNormalisation.from_dict(new.to_dict()) == new
