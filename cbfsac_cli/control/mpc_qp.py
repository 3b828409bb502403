"""The linearised MPC quadratic program and its two solvers.

One SQP step of the tracking MPC is the QP (absolute variables x_0..x_N, u_0..u_{N-1}, barrier slacks s_0..s_{N-1})

    min  sum_k (x_k - x_r,k)^T W_k (x_k - x_r,k) + sum_k ||u_k - u_r,k||^2_P + sum_k w_s,k (s_k + s_k^2)
    s.t. x_0 = x0,   x_{k+1} = A_k x_k + B_k u_k + c_k,
         b_x,k . x_k + b_x',k . x_{k+1} + b_u,k . u_k + s_k >= b_rhs,k,   s_k >= 0,
         u_min <= u_k <= u_max,   v_min <= v_k <= v_max (k >= 1).

`ClarabelQP` is the hot path: the sparsity pattern of P and A is built ONCE (explicit zeros kept), and each solve
only writes new values through Clarabel's data-update API (presolve off, so updates are allowed). Clarabel is an
interior-point solver and has no primal warm start; the warm start of the MPC is its linearisation point.
The tests check it against the same QP stated in cvxpy (tests/unit/_cvxpy_qp.py).

Pure: numpy/scipy/clarabel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import clarabel
import numpy as np
from scipy import sparse

NX = 4  # state [x, y, theta, v]
NU = 2  # input [a, omega]
_ACCEPTED = {"Solved", "AlmostSolved"}
# Gap/feasibility tolerance of the hot path: Clarabel's 1e-8 left input errors up to 1.5e-4 on random QPs; 1e-9 costs
# about one more interior-point iteration and stays within 1e-4 of a 1e-10 reference.
_TOL = 1e-9


@dataclass(frozen=True)
class QPData:
    """Values of one linearised MPC QP with horizon N (units as the state [m, m, rad, m/s] and input).

    x0: (4,) measured state. dyn_a (N, 4, 4), dyn_b (N, 4, 2), dyn_c (N, 4): x_{k+1} = A x_k + B u_k + c.
    state_weight: (N+1, 4, 4) symmetric PSD W_k; state_ref: (N+1, 4) target x_r,k.
    input_weight: (2,) diagonal of P; input_ref: (N, 2) u_r,k.
    bar_x, bar_xn: (N, 4), bar_u: (N, 2), bar_rhs: (N,): the barrier rows (all zero for "no ZCBF").
    slack_weight: w_s [-]. u_min, u_max: (2,) input box. v_min, v_max: speed bounds [m/s].
    first_slack_weight: w_s of the first stage's slack (None: w_s); set higher so the QP does not spend slack on
    the row the applied input must meet to ease the later rows that share h(x_1).
    """

    x0: np.ndarray
    dyn_a: np.ndarray
    dyn_b: np.ndarray
    dyn_c: np.ndarray
    state_weight: np.ndarray
    state_ref: np.ndarray
    input_weight: np.ndarray
    input_ref: np.ndarray
    bar_x: np.ndarray
    bar_xn: np.ndarray
    bar_u: np.ndarray
    bar_rhs: np.ndarray
    slack_weight: float
    u_min: np.ndarray
    u_max: np.ndarray
    v_min: float
    v_max: float
    first_slack_weight: float | None = None

    @property
    def horizon(self) -> int:
        return int(self.dyn_a.shape[0])


@dataclass(frozen=True)
class QPSolution:
    """Solver answer: status ("Solved", "AlmostSolved" are accepted), states (N+1, 4), inputs (N, 2), slacks (N,)."""

    status: str
    states: np.ndarray
    inputs: np.ndarray
    slacks: np.ndarray
    iterations: int

    @property
    def ok(self) -> bool:
        finite = bool(np.all(np.isfinite(self.states)) and np.all(np.isfinite(self.inputs)))
        return self.status in _ACCEPTED and finite


class _Layout:
    """Column indices of the variables and row offsets of the constraint blocks for horizon N."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.n_x = NX * (n + 1)
        self.n_var = self.n_x + NU * n + n
        self.x = np.arange(self.n_x).reshape(n + 1, NX)
        self.u = self.n_x + np.arange(NU * n).reshape(n, NU)
        self.s = self.n_x + NU * n + np.arange(n)
        self.n_eq = NX * (n + 1)
        self.row_bar = self.n_eq
        self.row_slack = self.row_bar + n
        self.row_u = self.row_slack + n
        self.row_v = self.row_u + 2 * NU * n
        self.n_rows = self.row_v + 2 * n


def _csc_with_order(
    rows: np.ndarray, cols: np.ndarray, shape: tuple[int, int]
) -> tuple[sparse.csc_matrix, np.ndarray]:
    """CSC pattern of the (row, col) slots and `order` such that csc.data = slot_values[order]."""
    ids = np.arange(1, rows.size + 1, dtype=float)
    mat = sparse.coo_matrix((ids, (rows, cols)), shape=shape).tocsc()
    order = mat.data.astype(np.int64) - 1
    return mat, order


def _p_pattern(lay: _Layout) -> tuple[np.ndarray, np.ndarray]:
    """Upper-triangular slots of P: each 4x4 state block (10), each input diagonal, each slack diagonal."""
    iu, ju = np.triu_indices(NX)
    rows = np.concatenate([lay.x[:, iu].ravel(), lay.u.ravel(), lay.s])
    cols = np.concatenate([lay.x[:, ju].ravel(), lay.u.ravel(), lay.s])
    return rows, cols


def _a_pattern(lay: _Layout) -> tuple[np.ndarray, np.ndarray]:
    """Slots of A block by block, in the order `_a_values` fills them (dense blocks: explicit zeros kept)."""
    n = lay.n
    k = np.arange(n)
    dyn_rows = NX + NX * k[:, None] + np.arange(NX)[None, :]  # (N, 4)
    bar_rows = lay.row_bar + k
    blocks = [
        (np.arange(NX), lay.x[0]),
        (dyn_rows, lay.x[1:]),
        (np.repeat(dyn_rows[:, :, None], NX, axis=2), np.repeat(lay.x[:-1][:, None, :], NX, axis=1)),
        (np.repeat(dyn_rows[:, :, None], NU, axis=2), np.repeat(lay.u[:, None, :], NX, axis=1)),
        (np.repeat(bar_rows[:, None], NX, axis=1), lay.x[:-1]),
        (np.repeat(bar_rows[:, None], NX, axis=1), lay.x[1:]),
        (np.repeat(bar_rows[:, None], NU, axis=1), lay.u),
        (bar_rows, lay.s),
        (lay.row_slack + k, lay.s),
        (lay.row_u + np.arange(NU * n), lay.u.ravel()),
        (lay.row_u + NU * n + np.arange(NU * n), lay.u.ravel()),
        (lay.row_v + k, lay.x[1:, 3]),
        (lay.row_v + n + k, lay.x[1:, 3]),
    ]
    rows = np.concatenate([np.ravel(r) for r, _ in blocks])
    cols = np.concatenate([np.ravel(c) for _, c in blocks])
    return rows, cols


_IU, _JU = np.triu_indices(NX)
_IU_FLAT = _IU * NX + _JU  # upper-triangle positions in a flattened 4 x 4 block


def slack_weights(data: QPData) -> np.ndarray:
    """w_s per stage (N,): the first stage's may be higher (QPData.first_slack_weight)."""
    weights = np.full(data.horizon, float(data.slack_weight))
    if data.first_slack_weight is not None:
        weights[0] = float(data.first_slack_weight)
    return weights


def _p_values(data: QPData) -> np.ndarray:
    n = data.horizon
    # Clarabel minimises 1/2 z^T P z + q^T z, hence the factors 2.
    return np.concatenate(
        [
            2.0 * data.state_weight.reshape(-1, NX * NX)[:, _IU_FLAT].ravel(),
            np.tile(2.0 * data.input_weight, n),
            2.0 * slack_weights(data),
        ]
    )


def _q_values(data: QPData) -> np.ndarray:
    wx = np.einsum("kij,kj->ki", data.state_weight, data.state_ref)
    return np.concatenate(
        [
            -2.0 * wx.ravel(),
            -2.0 * (data.input_ref * data.input_weight).ravel(),
            slack_weights(data),
        ]
    )


def _a_values(data: QPData) -> np.ndarray:
    n = data.horizon
    ones_n = np.ones(n)
    return np.concatenate(
        [
            np.ones(NX),
            np.ones(NX * n),
            -data.dyn_a.ravel(),
            -data.dyn_b.ravel(),
            -data.bar_x.ravel(),
            -data.bar_xn.ravel(),
            -data.bar_u.ravel(),
            -ones_n,
            -ones_n,
            np.ones(NU * n),
            -np.ones(NU * n),
            ones_n,
            -ones_n,
        ]
    )


def _b_values(data: QPData) -> np.ndarray:
    n = data.horizon
    return np.concatenate(
        [
            data.x0,
            data.dyn_c.ravel(),
            -data.bar_rhs,
            np.zeros(n),
            np.tile(data.u_max, n),
            -np.tile(data.u_min, n),
            np.full(n, data.v_max),
            np.full(n, -data.v_min),
        ]
    )


class ClarabelQP:
    """Hot path: Clarabel on a sparsity pattern built once; later solves only update values.

    rebuild=True creates a fresh solver each time on the same pattern (kept to measure what the update saves).
    time_limit_s caps one Clarabel solve [s] (0 = no limit).
    """

    def __init__(self, horizon: int, time_limit_s: float = 0.0, rebuild: bool = False) -> None:
        self._lay = _Layout(horizon)
        self._p_mat, self._p_order = _csc_with_order(
            *_p_pattern(self._lay), (self._lay.n_var, self._lay.n_var)
        )
        self._a_mat, self._a_order = _csc_with_order(
            *_a_pattern(self._lay), (self._lay.n_rows, self._lay.n_var)
        )
        self._cones = [
            clarabel.ZeroConeT(self._lay.n_eq),
            clarabel.NonnegativeConeT(self._lay.n_rows - self._lay.n_eq),
        ]
        self._settings = clarabel.DefaultSettings()
        self._settings.verbose = False
        self._settings.tol_gap_abs = self._settings.tol_gap_rel = self._settings.tol_feas = _TOL
        self._settings.presolve_enable = False  # data updates need the problem as given
        self._settings.input_sparse_dropzeros = False  # keep explicit zeros: the pattern must not change
        # Iterative refinement of the KKT solves off: on the 200 QPs of bench/mpc.py's episode it cost 35 % of the
        # solve time and the inputs stayed as close to a 1e-10 reference (max |du| 9e-5 without, 2e-4 with).
        self._settings.iterative_refinement_enable = False
        if time_limit_s > 0.0:
            self._settings.time_limit = time_limit_s
        self._rebuild = rebuild
        self._solver: Any = None

    @property
    def horizon(self) -> int:
        return self._lay.n

    def solve(self, data: QPData) -> QPSolution:
        """Solve the QP with `data`; a non-finite or failed answer comes back with ok == False (never raises)."""
        p_data = _p_values(data)[self._p_order]
        a_data = _a_values(data)[self._a_order]
        q, b = _q_values(data), _b_values(data)
        # One reduction per array: a NaN or inf anywhere makes its sum non-finite (the data are far from overflow).
        if not math.isfinite(float(p_data.sum()) + float(a_data.sum()) + float(q.sum()) + float(b.sum())):
            return self._failed("NonFiniteData")
        if self._solver is None or self._rebuild:
            self._p_mat.data[:] = p_data
            self._a_mat.data[:] = a_data
            self._solver = clarabel.DefaultSolver(self._p_mat, q, self._a_mat, b, self._cones, self._settings)
        else:
            # Lists, not arrays: the binding converts a list ~3x faster (52 us vs 140 us for the four).
            self._solver.update(P=p_data.tolist(), q=q.tolist(), A=a_data.tolist(), b=b.tolist())
        sol = self._solver.solve()
        return self._unpack(sol)

    def _unpack(self, sol: Any) -> QPSolution:
        z = np.asarray(sol.x, dtype=float)
        lay = self._lay
        return QPSolution(
            status=str(sol.status),
            states=z[lay.x],
            inputs=z[lay.u],
            slacks=z[lay.s],
            iterations=int(sol.iterations),
        )

    def _failed(self, status: str) -> QPSolution:
        n = self._lay.n
        return QPSolution(status, np.full((n + 1, NX), np.nan), np.full((n, NU), np.nan), np.full(n, np.nan), 0)
