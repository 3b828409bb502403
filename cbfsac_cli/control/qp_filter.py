"""The ZCBF-QP safety filter (paper eq:cbf_qp) with input bounds, three interchangeable solvers.

    u* = argmin ||u - u_Lambda||^2  s.t.  L_f h + L_g h u + alpha h >= 0,
                                          a_min <= a <= a_max,  |omega| <= omega_max.

The constraint comes as one control.zcbf.ZcbfRow, the half-plane L_g h . u >= c, c = -(L_f h + alpha h), in the
(a, omega) plane.
When the half-plane misses the box (no admissible input), the filter returns the defined fallback: among the
box points that maximise L_g h . u (the largest h_dot: hardest braking / turning toward safety) the one
closest to u_Lambda, and reports the shortfall as `slack` [m/s]. That is the lexicographic solution
"minimise the constraint violation first, then ||u - u_Lambda||^2", which is also what the exact-penalty QP

    min ||u - u_Lambda||^2 + M s   s.t.  n . u + s >= c / |L_g h|,  s >= 0,  box,   n = L_g h / |L_g h|

returns for a large enough M (on an infeasible instance: M > 2 x box diameter / min non-zero |n_i|); the
Clarabel and cvxpy paths solve that QP, the closed form computes the solution directly.

Every h is treated alike: below h = 0 the caller passes the extended class-K function's slope as alpha
(control.barrier.Barrier.rate) and the half-plane keeps its meaning for the stopping and braking forms. Where it
would not (the paper's form, whose derivatives flip sign with d_o - r_v, negative only with the centre inside
r_v), the controller applies the barrier's recovery input before the filter is asked (control.trackers).

Interface as safe-control-gym's filters: `certify(u_Lambda, row, bounds) -> (u, FilterInfo)`.
Pure: numpy, scipy.sparse, clarabel, cvxpy; never raises on an infeasible instance.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from cbfsac_cli.control.unicycle import InputBounds
from cbfsac_cli.control.zcbf import ZcbfRow

#: |L_g h| below this [s, m/rad] means h does not depend on u: the constraint is then 0 >= c.
_LG_ZERO = 1e-12
#: A component of L_g h smaller than this fraction of |L_g h| counts as zero when picking the fallback corner.
_TIE_FRACTION = 1e-9
#: Clarabel tolerances for the solver paths (see ClarabelFilter).
_TIGHT_TOLERANCES = {"tol_gap_abs": 1e-12, "tol_gap_rel": 1e-12, "tol_feas": 1e-12, "tol_ktratio": 1e-10}


@dataclass(frozen=True)
class FilterParams:
    """ZCBF-QP filter options.

    method: "closed_form" (hot path), "clarabel" (direct solver) or "cvxpy" (cvxpy + Clarabel).
    slack_penalty: M, exact-penalty weight on the normalised slack s (a distance in the (a, omega) plane) for
        the solver paths [same units as u]; exact when M > 2 x box diameter / min non-zero |n_i|.
    """

    method: str
    slack_penalty: float


class Bounds(Protocol):
    """What the filter needs of the input bounds (unicycle.InputBounds satisfies it)."""

    a_min: float
    a_max: float
    omega_max: float


@dataclass(frozen=True)
class FilterInfo:
    """What the filter did in one call.

    intervened: the CBF constraint was active (u differs from the box-clipped u_Lambda because of safety).
    infeasible: no input in the box satisfies the constraint; u is the fallback.
    slack: constraint shortfall at u, max(0, c - L_g h u) [m/s]; 0 when feasible.
    clipped: u_Lambda itself lay outside the input box.
    constraint: L_f h + L_g h u + alpha h at the returned u [m/s] (>= 0 unless infeasible).
    """

    intervened: bool
    infeasible: bool
    slack: float
    clipped: bool
    constraint: float


def tightened_bounds(bounds: InputBounds, v: float, dt: float) -> InputBounds:
    """Bounds with a limited so that v + a dt stays in [v_min, v_max] [m/s] over one control period dt [s].

    Keeps the filter from commanding reverse (v < 0) when braking is the safe direction.
    """
    a_lo = max(bounds.a_min, min(0.0, (bounds.v_min - v) / dt))
    a_hi = min(bounds.a_max, max(0.0, (bounds.v_max - v) / dt))
    return dataclasses.replace(bounds, a_min=a_lo, a_max=a_hi)


def _clip(value: float, lo: float, hi: float) -> float:
    return lo if value < lo else hi if value > hi else value


def _fallback(u0: float, u1: float, n0: float, n1: float, lo: tuple, hi: tuple) -> tuple[float, float]:
    """The box point maximising n . u, ties (n_i ~ 0) broken toward u_Lambda."""
    tie = _TIE_FRACTION * math.hypot(n0, n1)
    a = hi[0] if n0 > tie else lo[0] if n0 < -tie else _clip(u0, lo[0], hi[0])
    w = hi[1] if n1 > tie else lo[1] if n1 < -tie else _clip(u1, lo[1], hi[1])
    return a, w


def _on_line(
    u0: float, u1: float, n0: float, n1: float, c: float, lo: tuple, hi: tuple
) -> tuple[float, float]:
    """Closest point to u_Lambda on the segment {n . u = c} inside the box (assumed non-empty)."""
    nn = n0 * n0 + n1 * n1
    step = (c - (n0 * u0 + n1 * u1)) / nn
    p0, p1 = u0 + step * n0, u1 + step * n1  # projection of u_Lambda onto the line
    t0, t1 = -n1, n0  # direction along the line; ||p + s t - u_Lambda||^2 is minimal at s = 0
    s_lo, s_hi = -math.inf, math.inf
    for p, t, low, high in ((p0, t0, lo[0], hi[0]), (p1, t1, lo[1], hi[1])):
        if t != 0.0:
            sa, sb = (low - p) / t, (high - p) / t
            s_lo, s_hi = max(s_lo, min(sa, sb)), min(s_hi, max(sa, sb))
    s = 0.0 if s_lo <= 0.0 <= s_hi else (s_lo if s_lo > 0.0 else s_hi)
    # Rounding can leave the point a hair outside the box; the clip costs nothing in optimality.
    return _clip(p0 + s * t0, lo[0], hi[0]), _clip(p1 + s * t1, lo[1], hi[1])


def certify_closed_form(u_Lambda: np.ndarray, row: ZcbfRow, bounds: Bounds) -> tuple[np.ndarray, FilterInfo]:
    """Exact ZCBF-QP solution by KKT cases: box-clipped u_Lambda, else on the constraint line, else fallback.

    If the box-clipped u_Lambda satisfies the half-plane it is optimal; otherwise the constraint is active and
    the optimum is the closest point of the line segment inside the box. ~ a few us in pure Python floats.
    """
    lo, hi = (bounds.a_min, -bounds.omega_max), (bounds.a_max, bounds.omega_max)
    u0, u1 = float(u_Lambda[0]), float(u_Lambda[1])
    n0, n1 = float(row.lg[0]), float(row.lg[1])
    c = row.c
    a, w = _clip(u0, lo[0], hi[0]), _clip(u1, lo[1], hi[1])
    clipped = a != u0 or w != u1
    intervened = infeasible = False
    if n0 * a + n1 * w < c:
        intervened = True
        best0, best1 = _fallback(u0, u1, n0, n1, lo, hi)
        if math.hypot(n0, n1) <= _LG_ZERO or n0 * best0 + n1 * best1 < c:
            infeasible, (a, w) = True, (best0, best1)
        else:
            a, w = _on_line(u0, u1, n0, n1, c, lo, hi)
    return np.array([a, w]), _info(a, w, n0, n1, c, intervened, infeasible, clipped)


def _info(
    a: float, w: float, n0: float, n1: float, c: float, intervened: bool, infeasible: bool, clipped: bool
) -> FilterInfo:
    value = n0 * a + n1 * w - c
    return FilterInfo(
        intervened=intervened,
        infeasible=infeasible,
        slack=max(0.0, -value) if infeasible else 0.0,
        clipped=clipped,
        constraint=value,
    )


def _classify(u_Lambda: np.ndarray, u: np.ndarray, lg: np.ndarray, c: float, bounds: Bounds) -> FilterInfo:
    """FilterInfo for a solver's answer, judged the same way as the closed form."""
    lo, hi = (bounds.a_min, -bounds.omega_max), (bounds.a_max, bounds.omega_max)
    u0, u1 = float(u_Lambda[0]), float(u_Lambda[1])
    a0, w0 = _clip(u0, lo[0], hi[0]), _clip(u1, lo[1], hi[1])
    n0, n1 = float(lg[0]), float(lg[1])
    intervened = n0 * a0 + n1 * w0 < c
    best0, best1 = _fallback(u0, u1, n0, n1, lo, hi)
    infeasible = intervened and (math.hypot(n0, n1) <= _LG_ZERO or n0 * best0 + n1 * best1 < c)
    return _info(float(u[0]), float(u[1]), n0, n1, c, intervened, infeasible, a0 != u0 or w0 != u1)


def _normalised(lg: np.ndarray, c: float) -> tuple[np.ndarray, float]:
    """(n, c / |L_g h|): the constraint row scaled so the slack is a distance in the input plane (|L_g h| > 0:
    a row free of u never reaches a solver, _input_free)."""
    norm = float(np.hypot(lg[0], lg[1]))
    return np.asarray(lg, dtype=float) / norm, c / norm


def _input_free(u_Lambda: np.ndarray, row: ZcbfRow, bounds: Bounds) -> tuple[np.ndarray, FilterInfo] | None:
    """The answer where the row does not depend on u (|L_g h| ~ 0): the box-clipped u_Lambda, as the closed form
    gives it; None otherwise. The solver paths take it without solving: on that degenerate row Clarabel stopped
    1.2e-4 inside the box bound (hypothesis: u_Lambda (3, 0), lf -1, lg 0, h 0)."""
    if float(np.hypot(row.lg[0], row.lg[1])) > _LG_ZERO:
        return None
    u = np.clip(np.asarray(u_Lambda, dtype=float), [bounds.a_min, -bounds.omega_max], [bounds.a_max, bounds.omega_max])
    return u, _classify(u_Lambda, u, row.lg, row.c, bounds)


def _solver_row(row: ZcbfRow) -> tuple[float, np.ndarray, float]:
    """(c, n, c / |L_g h|) of the constraint L_g h . u >= c, as the solver paths state it."""
    n, c_n = _normalised(row.lg, row.c)
    return row.c, n, c_n


class ClarabelFilter:
    """The exact-penalty QP in z = [a, omega, s], solved with clarabel.DefaultSolver directly.

    Clarabel form: min 1/2 z'Pz + q'z s.t. A z + s_c = b, s_c in the non-negative cone (6 rows).
    """

    def __init__(self, slack_penalty: float) -> None:
        import clarabel  # deferred: the closed form needs no solver
        from scipy import sparse

        self._clarabel, self._sparse = clarabel, sparse
        self.slack_penalty = slack_penalty
        self._P = sparse.csc_matrix(np.diag([2.0, 2.0, 0.0]))
        self._settings = clarabel.DefaultSettings()
        self._settings.verbose = False
        # u_Lambda on a box face with a zero multiplier converges as sqrt(tol): default tolerances leave u ~1e-4
        # off the closed form, these ~1e-6.
        for name, value in _TIGHT_TOLERANCES.items():
            setattr(self._settings, name, value)
        self._cones = [clarabel.NonnegativeConeT(6)]

    def certify(self, u_Lambda: np.ndarray, row: ZcbfRow, bounds: Bounds) -> tuple[np.ndarray, FilterInfo]:
        free = _input_free(u_Lambda, row, bounds)
        if free is not None:
            return free
        c, n, c_n = _solver_row(row)
        A = np.array(
            [
                [-n[0], -n[1], -1.0],  # n.u + s >= c_n
                [0.0, 0.0, -1.0],  # s >= 0
                [1.0, 0.0, 0.0],
                [0.0, 1.0, 0.0],
                [-1.0, 0.0, 0.0],
                [0.0, -1.0, 0.0],
            ]
        )
        b = np.array([-c_n, 0.0, bounds.a_max, bounds.omega_max, -bounds.a_min, bounds.omega_max])
        q = np.array([-2.0 * u_Lambda[0], -2.0 * u_Lambda[1], self.slack_penalty])
        A = self._sparse.csc_matrix(A)
        solver = self._clarabel.DefaultSolver(self._P, q, A, b, self._cones, self._settings)
        u = np.asarray(solver.solve().x[:2], dtype=float)
        u = np.clip(u, [bounds.a_min, -bounds.omega_max], [bounds.a_max, bounds.omega_max])
        return u, _classify(u_Lambda, u, row.lg, c, bounds)


class CvxpyFilter:
    """The same exact-penalty QP written in cvxpy (DPP parameters, compiled once) and solved with Clarabel."""

    def __init__(self, slack_penalty: float) -> None:
        import cvxpy as cp  # deferred: heavy import, only for cross-checks and benchmarks

        self._u = cp.Variable(2)
        self._s = cp.Variable(nonneg=True)
        self._u_Lambda = cp.Parameter(2)
        self._n = cp.Parameter(2)
        self._c = cp.Parameter()
        self._lo = cp.Parameter(2)
        self._hi = cp.Parameter(2)
        objective = cp.Minimize(cp.sum_squares(self._u - self._u_Lambda) + slack_penalty * self._s)
        constraints = [self._n @ self._u + self._s >= self._c, self._u >= self._lo, self._u <= self._hi]
        self._problem = cp.Problem(objective, constraints)
        self._solver = cp.CLARABEL

    def certify(self, u_Lambda: np.ndarray, row: ZcbfRow, bounds: Bounds) -> tuple[np.ndarray, FilterInfo]:
        free = _input_free(u_Lambda, row, bounds)
        if free is not None:
            return free
        c, n, c_n = _solver_row(row)
        self._u_Lambda.value = np.asarray(u_Lambda, dtype=float)
        self._n.value, self._c.value = n, c_n
        self._lo.value = np.array([bounds.a_min, -bounds.omega_max])
        self._hi.value = np.array([bounds.a_max, bounds.omega_max])
        self._problem.solve(solver=self._solver, **_TIGHT_TOLERANCES)
        u = np.clip(np.asarray(self._u.value, dtype=float), self._lo.value, self._hi.value)
        return u, _classify(u_Lambda, u, row.lg, c, bounds)


class QPFilter:
    """The ZCBF-QP filter the episode runner holds: `certify(...)` dispatches to the configured method."""

    def __init__(self, params: FilterParams) -> None:
        self.params = params
        if params.method == "closed_form":
            self.certify = certify_closed_form
        elif params.method == "clarabel":
            self.certify = ClarabelFilter(params.slack_penalty).certify
        elif params.method == "cvxpy":
            self.certify = CvxpyFilter(params.slack_penalty).certify
        else:
            raise ValueError(f"unknown filter method {params.method!r} (closed_form, clarabel, cvxpy)")
