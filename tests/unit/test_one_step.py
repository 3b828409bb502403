"""The one-step certificate's move toward braking: its batched bisection must land where a bisection that asks
the model one input at a time lands, bit for bit (control/one_step.py)."""

from __future__ import annotations

import numpy as np
from _control_helpers import JACKAL_BOUNDS
from hypothesis import given, settings
from hypothesis import strategies as st

from cbfsac_cli.config import load_config
from cbfsac_cli.control import one_step
from cbfsac_cli.control.one_step import BISECTIONS, TOLERANCE, OneStepCertificate
from cbfsac_cli.control.qp_filter import FilterInfo, FilterParams, QPFilter
from cbfsac_cli.geometry.esdf import esdf_from_occupied
from cbfsac_cli.runtime.params import barrier

CERTIFICATE = OneStepCertificate(barrier(load_config()), QPFilter(FilterParams("closed_form", 1e3)), 0.1)
INFO = FilterInfo(intervened=True, infeasible=False, slack=0.0, clipped=False, constraint=0.0)


def one_query_per_step(x: np.ndarray, field: object, u: np.ndarray, safe: np.ndarray,
                       target: float) -> tuple[np.ndarray, float]:
    """The plain bisection from u toward `safe` (which meets the target), one model query per step."""
    lo, hi, margin = 0.0, 1.0, float(CERTIFICATE.h_after(x, safe, field)) - target
    for _ in range(BISECTIONS):
        mid = 0.5 * (lo + hi)
        tried = float(CERTIFICATE.h_after(x, u + mid * (safe - u), field)) - target
        if tried >= -TOLERANCE:
            hi, margin = mid, tried
        else:
            lo = mid
    return u + hi * (safe - u), margin


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_the_batched_bisection_lands_where_the_one_by_one_bisection_does(seed: int) -> None:
    rng = np.random.default_rng(seed)
    field = esdf_from_occupied(rng.random((80, 80)) < 0.01, np.zeros(2), 0.05, 2.0)
    x = np.array([rng.uniform(0.5, 3.5), rng.uniform(0.5, 3.5), rng.uniform(-3.0, 3.0), rng.uniform(0.0, 2.0)])
    u_desired = rng.uniform([-3.0, -1.8], [3.0, 1.8])
    h_now = float(CERTIFICATE.h_after(x, np.zeros(2), field))
    target = CERTIFICATE.target(h_now, float(rng.uniform(0.1, 3.0)), float(x[3]))
    u, info = CERTIFICATE._toward_braking(x, field, u_desired, u_desired, target, JACKAL_BOUNDS, INFO)
    if info.infeasible:  # no braking input meets the target: nothing was bisected
        return
    a_stop, w_max = JACKAL_BOUNDS.a_min, JACKAL_BOUNDS.omega_max
    candidates = np.array([[a_stop, u_desired[1]], [a_stop, 0.0], [a_stop, w_max], [a_stop, -w_max], [0.0, 0.0]])
    margins = CERTIFICATE.h_after(x, candidates, field) - target
    meets = np.flatnonzero(margins >= -TOLERANCE)
    safe = candidates[meets[int(np.argmin(np.sum((candidates[meets] - u_desired) ** 2, axis=1)))]]
    expected_u, expected_margin = one_query_per_step(x, field, u_desired, safe, target)
    assert np.array_equal(u, expected_u)
    assert info.constraint == expected_margin / CERTIFICATE.dt


def test_the_bisection_rounds_add_up_to_the_bisections() -> None:
    assert sum(one_step._bisection_rounds()) == BISECTIONS
    assert max(one_step._bisection_rounds()) <= one_step.BATCH_LEVELS
