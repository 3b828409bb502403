"""The MPC's QP (cbfsac_cli.control.mpc_qp) stated in cvxpy: the reference answer the tests check ClarabelQP,
the hot path, against. Not in the package: nothing but the tests uses it (~10x slower)."""

from __future__ import annotations

from typing import Any

import numpy as np

from cbfsac_cli.control.mpc_qp import NU, NX, QPData, QPSolution, slack_weights


class CvxpyQP:
    """The same QP in cvxpy + Clarabel, DPP-compliant (compiled once, parameters only in affine positions).

    The tests' reference answer for ClarabelQP.
    """

    def __init__(self, horizon: int) -> None:
        import cvxpy as cp  # heavy import, only where the reference is wanted

        self._cp = cp
        n = horizon
        self.x = cp.Variable((n + 1, NX))
        self.u = cp.Variable((n, NU))
        self.s = cp.Variable(n)
        self.par: dict[str, Any] = {
            "x0": cp.Parameter(NX),
            "a": [cp.Parameter((NX, NX)) for _ in range(n)],
            "b": [cp.Parameter((NX, NU)) for _ in range(n)],
            "c": cp.Parameter((n, NX)),
            "sqrt_w": [cp.Parameter((NX, NX)) for _ in range(n + 1)],
            "sqrt_w_ref": cp.Parameter((n + 1, NX)),
            "sqrt_p": cp.Parameter(NU, nonneg=True),
            "sqrt_p_ref": cp.Parameter((n, NU)),
            "bar_x": cp.Parameter((n, NX)),
            "bar_xn": cp.Parameter((n, NX)),
            "bar_u": cp.Parameter((n, NU)),
            "bar_rhs": cp.Parameter(n),
            "w_s": cp.Parameter(n, nonneg=True),
            "u_min": cp.Parameter(NU),
            "u_max": cp.Parameter(NU),
            "v_min": cp.Parameter(),
            "v_max": cp.Parameter(),
        }
        self.problem = cp.Problem(cp.Minimize(self._cost(n)), self._constraints(n))

    def _cost(self, n: int) -> Any:
        cp, par = self._cp, self.par
        # sum_squares(S x - S x_r) with S x_r its own parameter: S @ (x - x_r) would be a product of parameters.
        state = sum(cp.sum_squares(par["sqrt_w"][k] @ self.x[k] - par["sqrt_w_ref"][k]) for k in range(n + 1))
        inputs = cp.sum_squares(self.u @ cp.diag(par["sqrt_p"]) - par["sqrt_p_ref"])
        slack = par["w_s"] @ self.s + cp.sum(cp.multiply(par["w_s"], cp.square(self.s)))
        return state + inputs + slack

    def _constraints(self, n: int) -> list[Any]:
        cp, par, x, u, s = self._cp, self.par, self.x, self.u, self.s
        cons = [x[0] == par["x0"], s >= 0]
        cons += [x[k + 1] == par["a"][k] @ x[k] + par["b"][k] @ u[k] + par["c"][k] for k in range(n)]
        barrier = (
            cp.sum(cp.multiply(par["bar_x"], x[:-1]), axis=1)
            + cp.sum(cp.multiply(par["bar_xn"], x[1:]), axis=1)
            + cp.sum(cp.multiply(par["bar_u"], u), axis=1)
            + s
        )
        cons += [barrier >= par["bar_rhs"]]
        for j in range(NU):
            cons += [u[:, j] >= par["u_min"][j], u[:, j] <= par["u_max"][j]]
        cons += [x[1:, 3] >= par["v_min"], x[1:, 3] <= par["v_max"]]
        return cons

    def solve(self, data: QPData) -> QPSolution:
        """Set the parameters from `data` and solve with Clarabel through cvxpy."""
        par = self.par
        sqrt_w = [_psd_sqrt(w) for w in data.state_weight]
        sqrt_p = np.sqrt(data.input_weight)
        values: dict[str, Any] = {
            "x0": data.x0,
            "c": data.dyn_c,
            "sqrt_w_ref": np.array([sw @ r for sw, r in zip(sqrt_w, data.state_ref, strict=True)]),
            "sqrt_p": sqrt_p,
            "sqrt_p_ref": data.input_ref * sqrt_p,
            "bar_x": data.bar_x,
            "bar_xn": data.bar_xn,
            "bar_u": data.bar_u,
            "bar_rhs": data.bar_rhs,
            "w_s": slack_weights(data),
            "u_min": data.u_min,
            "u_max": data.u_max,
            "v_min": data.v_min,
            "v_max": data.v_max,
        }
        for name, value in values.items():
            par[name].value = value
        for k in range(data.horizon):
            par["a"][k].value = data.dyn_a[k]
            par["b"][k].value = data.dyn_b[k]
        for k, sw in enumerate(sqrt_w):
            par["sqrt_w"][k].value = sw
        # Tight tolerances: this is the reference answer (cvxpy's reformulation is less accurate at the defaults).
        self.problem.solve(solver="CLARABEL", tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10, tol_ktratio=1e-8)
        status = "Solved" if self.problem.status == "optimal" else str(self.problem.status)
        if status != "Solved":
            n = data.horizon
            return QPSolution(status, np.full((n + 1, NX), np.nan), np.full((n, NU), np.nan), np.full(n, np.nan), 0)
        return QPSolution(status, self.x.value, self.u.value, self.s.value, 0)


def _psd_sqrt(w: np.ndarray) -> np.ndarray:
    """S with S^T S = W for a symmetric PSD W (eigen square root; tiny negative eigenvalues clipped)."""
    vals, vecs = np.linalg.eigh(0.5 * (w + w.T))
    return np.sqrt(np.clip(vals, 0.0, None))[:, None] * vecs.T
