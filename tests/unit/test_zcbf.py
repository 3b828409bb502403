"""ZCBF h (eq:h_func_def) and its Lie derivatives along the 2nd-order unicycle, against finite differences."""

from __future__ import annotations

import math

import numpy as np
from _control_helpers import D1, R_V, DiscField, WallField
from hypothesis import given, settings
from hypothesis import strategies as st

from cbfsac_cli.control import unicycle, zcbf
from cbfsac_cli.control.zcbf import grad_h, h, lie_derivatives
from cbfsac_cli.geometry.field import FieldSample


def _h_at(field, x: np.ndarray) -> float:
    return h(x, field.sample(x[0], x[1]), R_V, D1)


def _random_world(seed: int) -> tuple[DiscField, np.ndarray]:
    """A few random discs and a state outside all of them, away from distance-field ridges."""
    rng = np.random.default_rng(seed)
    k = int(rng.integers(1, 5))
    field = DiscField(rng.uniform(-3.0, 3.0, size=(k, 2)), rng.uniform(0.2, 1.0, size=k))
    while True:
        p = rng.uniform(-4.0, 4.0, size=2)
        if field.distance(p[None])[0] > 0.05 and field.gap(*p) > 0.05:
            break
    x = np.array([p[0], p[1], rng.uniform(-math.pi, math.pi), rng.uniform(0.0, 2.0)])
    return field, x


def test_h_matches_the_paper_formula_on_a_wall() -> None:
    field = WallField(np.array([0.0, 1.0]), 0.0)  # obstacle below y = 0, d_o = y
    x = np.array([0.3, 1.5, math.pi / 2, 1.0])  # heading straight away from the wall
    expected = (1.5 - R_V) * math.exp(1.0 - 1.0 * D1)
    assert math.isclose(_h_at(field, x), expected, rel_tol=1e-12)


def test_h_is_smaller_heading_at_the_obstacle_and_faster() -> None:
    field = WallField(np.array([0.0, 1.0]), 0.0)
    away, toward = np.array([0.0, 1.0, math.pi / 2, 1.0]), np.array([0.0, 1.0, -math.pi / 2, 1.0])
    assert _h_at(field, toward) < _h_at(field, away)
    assert _h_at(field, np.array([0.0, 1.0, 0.0, 2.0])) < _h_at(field, np.array([0.0, 1.0, 0.0, 0.5]))


def test_h_changes_sign_at_the_safe_set_boundary() -> None:
    field = WallField(np.array([1.0, 0.0]), 0.0)
    assert _h_at(field, np.array([R_V + 1e-3, 0.0, 0.0, 1.0])) > 0.0
    assert _h_at(field, np.array([R_V - 1e-3, 0.0, 0.0, 1.0])) < 0.0


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_grad_h_matches_central_differences(seed: int) -> None:
    field, x = _random_world(seed)
    eps = 1e-6
    diffs = [_h_at(field, x + eps * e) - _h_at(field, x - eps * e) for e in np.eye(4)]
    numeric = np.array(diffs) / (2 * eps)
    analytic = grad_h(x, field.sample(x[0], x[1]), R_V, D1)
    np.testing.assert_allclose(analytic, numeric, rtol=1e-5, atol=1e-6)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), a=st.floats(-3.0, 3.0), omega=st.floats(-1.8, 1.8))
def test_lie_derivatives_match_h_dot_along_the_dynamics(seed: int, a: float, omega: float) -> None:
    field, x = _random_world(seed)
    u = np.array([a, omega])
    lf, lg = lie_derivatives(x, field.sample(x[0], x[1]), R_V, D1)
    eps = 1e-6
    x_dot = unicycle.dynamics(x, u)
    h_dot = (_h_at(field, x + eps * x_dot) - _h_at(field, x - eps * x_dot)) / (2 * eps)
    assert math.isclose(lf + float(lg @ u), h_dot, rel_tol=1e-5, abs_tol=1e-6)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_lg_h_is_ordered_a_then_omega(seed: int) -> None:
    field, x = _random_world(seed)
    sample = field.sample(x[0], x[1])
    _, lg = lie_derivatives(x, sample, R_V, D1)
    dh = grad_h(x, sample, R_V, D1)
    assert lg[0] == dh[3] and lg[1] == dh[2]
    # Braking raises h whenever the robot is outside the obstacle set (d_o > r_v).
    if sample.d > R_V:
        assert lg[0] < 0.0


def test_the_hessian_term_matters() -> None:
    """Dropping the Hessian gives a wrong L_f h near a curved obstacle: guard against that shortcut."""
    field = DiscField(np.array([[0.0, 0.0]]), np.array([0.5]))
    x = np.array([1.0, 0.2, 2.5, 1.5])
    sample = field.sample(x[0], x[1])
    lf, _ = lie_derivatives(x, sample, R_V, D1)
    flat = type(sample)(d=sample.d, grad=sample.grad, hess=np.zeros((2, 2)))
    lf_flat, _ = lie_derivatives(x, flat, R_V, D1)
    assert abs(lf - lf_flat) > 1e-2


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_batch_h_and_grad_h_equal_the_per_state_functions(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = 7
    x = np.column_stack([rng.uniform(-2, 2, n), rng.uniform(-2, 2, n), rng.uniform(-4, 4, n), rng.uniform(0, 2, n)])
    d = rng.uniform(0.0, 2.0, n)
    grad = rng.normal(size=(n, 2))
    hess = rng.normal(size=(n, 2, 2))
    hs = zcbf.h_batch(x, d, grad, R_V, D1)
    gs = zcbf.grad_h_batch(x, d, grad, hess, R_V, D1)
    for k in range(n):
        sample = FieldSample(d=float(d[k]), grad=grad[k], hess=hess[k])
        assert math.isclose(hs[k], zcbf.h(x[k], sample, R_V, D1), rel_tol=1e-12, abs_tol=1e-12)
        np.testing.assert_allclose(gs[k], zcbf.grad_h(x[k], sample, R_V, D1), rtol=1e-12, atol=1e-12)
