"""ZCBF-QP filter (eq:cbf_qp with input bounds): closed form vs Clarabel direct vs cvxpy + Clarabel."""

from __future__ import annotations

import numpy as np
import pytest
from _control_helpers import JACKAL_BOUNDS
from hypothesis import given, settings
from hypothesis import strategies as st

from cbfsac_cli.control.qp_filter import (
    ClarabelFilter,
    CvxpyFilter,
    FilterParams,
    QPFilter,
    certify_closed_form,
    tightened_bounds,
)
from cbfsac_cli.control.zcbf import ZcbfRow

M = 1e4  # exact-penalty weight for the solver paths; exact for the instances drawn below
B = JACKAL_BOUNDS

# L_g h components either exactly zero or clearly non-zero, so the fallback corner is well defined for M.
_component = st.one_of(st.just(0.0), st.floats(0.05, 3.0), st.floats(-3.0, -0.05))
_instance = st.tuples(
    st.floats(-5.0, 5.0),  # a of u_Lambda (may lie outside the box)
    st.floats(-3.0, 3.0),  # omega of u_Lambda
    st.floats(-10.0, 10.0),  # L_f h
    _component,
    _component,
    st.floats(0.0, 2.0),  # h (below 0: the same row, see test_a_negative_h_is_the_same_half_plane)
    st.floats(0.5, 8.0),  # alpha
)


@pytest.fixture(scope="module")
def solvers() -> tuple[ClarabelFilter, CvxpyFilter]:
    return ClarabelFilter(M), CvxpyFilter(M)


def _unpack(inst: tuple) -> tuple[np.ndarray, float, np.ndarray, float, float]:
    a, w, lf, g0, g1, h, alpha = inst
    return np.array([a, w]), lf, np.array([g0, g1]), h, alpha


@settings(max_examples=80, deadline=None)
@given(inst=_instance)
def test_three_paths_agree(solvers, inst) -> None:
    args = _unpack(inst)
    u_cf, info_cf = certify_closed_form(args[0], ZcbfRow.continuous(*args[1:]), B)
    for solver in solvers:
        u, info = solver.certify(args[0], ZcbfRow.continuous(*args[1:]), B)
        np.testing.assert_allclose(u, u_cf, atol=1e-5)
        assert info.infeasible == info_cf.infeasible and info.intervened == info_cf.intervened


@settings(max_examples=100, deadline=None)
@given(inst=_instance, h=st.floats(-0.5, -1e-6))
def test_a_negative_h_is_the_same_half_plane(inst, h: float) -> None:
    """Outside C the filter solves the same row L_g h u >= -(L_f h + alpha h) (the caller passes the extended
    class-K slope as alpha): the answer equals the h = 0 instance with L_f h + alpha h folded into L_f h. It used
    to return hardest braking, counted infeasible, whatever the row allowed."""
    u_Lambda, lf, lg, _, alpha = _unpack(inst)
    u, info = certify_closed_form(u_Lambda, ZcbfRow.continuous(lf, lg, h, alpha), B)
    u0, info0 = certify_closed_form(u_Lambda, ZcbfRow.continuous(lf + alpha * h, lg, 0.0, alpha), B)
    np.testing.assert_allclose(u, u0, atol=1e-12)
    assert (info.infeasible, info.intervened) == (info0.infeasible, info0.intervened)


@settings(max_examples=200, deadline=None)
@given(inst=_instance)
def test_closed_form_is_feasible_and_no_sampled_feasible_point_is_closer(inst) -> None:
    u_Lambda, lf, lg, h, alpha = _unpack(inst)
    u, info = certify_closed_form(u_Lambda, ZcbfRow.continuous(lf, lg, h, alpha), B)
    assert B.a_min <= u[0] <= B.a_max and abs(u[1]) <= B.omega_max
    axes = np.meshgrid(np.linspace(B.a_min, B.a_max, 61), np.linspace(-B.omega_max, B.omega_max, 61))
    grid = np.stack(axes, -1).reshape(-1, 2)
    value = lf + grid @ lg + alpha * h
    if info.infeasible:
        assert info.slack > 0.0 and np.all(value < 0.0)
        # The fallback maximises h_dot over the box.
        assert lf + u @ lg + alpha * h >= value.max() - 1e-9
    else:
        assert info.constraint >= -1e-9 and info.slack == 0.0
        closer = np.linalg.norm(grid[value >= 0.0] - u_Lambda, axis=1)
        assert closer.size == 0 or np.linalg.norm(u - u_Lambda) <= closer.min() + 1e-9


def test_safe_input_passes_unchanged() -> None:
    u, info = certify_closed_form(np.array([1.0, 0.5]), ZcbfRow.continuous(1.0, np.array([-0.2, 0.1]), 1.0, 4.0), B)
    np.testing.assert_array_equal(u, [1.0, 0.5])
    assert not info.intervened and not info.infeasible and not info.clipped


def test_unsafe_acceleration_is_replaced_by_braking_on_the_constraint() -> None:
    # Only a matters (L_g h = [-1, 0]): constraint 0.5 - a + 4 * 0.1 >= 0 -> a <= 0.9.
    u, info = certify_closed_form(np.array([2.5, 0.3]), ZcbfRow.continuous(0.5, np.array([-1.0, 0.0]), 0.1, 4.0), B)
    np.testing.assert_allclose(u, [0.9, 0.3])
    assert info.intervened and not info.infeasible and abs(info.constraint) < 1e-12


def test_infeasible_falls_back_to_hardest_braking_and_turn_toward_safety() -> None:
    # h_dot <= -20 + 3 + 1.8 < 0 everywhere in the box: brake fully and turn to the side that raises h.
    u, info = certify_closed_form(np.array([1.0, 0.0]), ZcbfRow.continuous(-20.0, np.array([-1.0, 1.0]), 0.0, 4.0), B)
    np.testing.assert_allclose(u, [B.a_min, B.omega_max])
    assert info.infeasible and info.intervened
    assert info.slack == pytest.approx(20.0 - 3.0 - 1.8)


def test_zero_lg_with_violated_constraint_keeps_clipped_input() -> None:
    u, info = certify_closed_form(np.array([9.0, 0.0]), ZcbfRow.continuous(-1.0, np.zeros(2), 0.0, 4.0), B)
    np.testing.assert_allclose(u, [B.a_max, 0.0])
    assert info.infeasible and info.clipped and info.slack == pytest.approx(1.0)


def test_tightened_bounds_forbid_reversing() -> None:
    tight = tightened_bounds(B, v=0.1, dt=0.1)
    assert tight.a_min == pytest.approx(-1.0) and tight.a_max == B.a_max
    assert tightened_bounds(B, v=1.95, dt=0.1).a_max == pytest.approx(0.5)


def test_dispatch_by_method() -> None:
    row = ZcbfRow.continuous(0.5, np.array([-1.0, 0.0]), 0.1, 4.0)
    for method in ("closed_form", "clarabel", "cvxpy"):
        u, _ = QPFilter(FilterParams(method=method, slack_penalty=M)).certify(np.array([2.5, 0.3]), row, B)
        np.testing.assert_allclose(u, [0.9, 0.3], atol=1e-5)
    with pytest.raises(ValueError, match="unknown filter method"):
        QPFilter(FilterParams(method="nlopt", slack_penalty=M))
