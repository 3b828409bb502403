"""Tracking MPC with the ZCBF at every stage of the horizon (paper VI-A, eq:ocp_no_cbf).

Prediction model: the midpoint-rule unicycle of control.mpc_model (with the parameters and the cost weights);
the QP and its solver: control.mpc_qp.

Cost: sum_{k=1}^{N-1} ||x_k - x_r,k||^2_Q + sum_{k=0}^{N-1} ||u_k - u_r,k||^2_P + ||x_N - x_r,N||^2_M, on the state
augmented with the tracking errors of eq:track_err, y_e = n_r . (p - r) (n_r = [-sin theta_r, cos theta_r]) and
theta_e = theta - theta_r: Q and M weigh [x, y, theta, v, y_e, theta_e]. Both errors are linear in x given the
reference, so they enter the QP as extra quadratic terms, not extra variables. u_0 is penalised too (the paper's
input sum starts at k=1, which would leave u_0 free but for the dynamics).

Barrier, per stage k = 0..N-1, for the ZCBF h of control.barrier (zcbf.form: the stopping form by default, the
braking form, the paper's eq:h_func_def), alpha constant over the horizon (updated by the caller each cycle) and in
1/s in both row forms, softened by a slack s_k >= 0 with penalty w_s (s_k + s_k^2) so the QP is always feasible;
s_k > 0 is reported as a violation:
  * barrier_form "discrete" (default): the discrete-time ZCBF h(x_{k+1}) >= (1 - alpha dt) h(x_k) on the
    predicted states. With the stopping (or braking) barrier, braking keeps h from falling, so the rows stay
    satisfiable and a smaller alpha only removes inputs: the closed loop gets safer as alpha falls
    (docs/barrier-forms.md).
  * barrier_form "continuous": the paper's OCP row L_f h(x_k) + L_g h(x_k) u_k + alpha h(x_k) >= 0 (point forms
    only: the stopping form reads the field along a path, which these rows' Hessian terms cannot).
Nonlinear dynamics and the ESDF barrier are handled by sequential linearisation (SQP): the first QP is linearised
around the previous plan's inputs rolled out from the measured state, each further one around the last QP's plan,
up to sqp_iterations (2 by default: on cluttered test worlds 1 left 0-5 of 12 safe, 2 gave 9-10 of 12), stopping
early when a plan lies within sqp_step_tol of its linearisation point (bench/mpc.py: in half the cycles the first
plan moves < 2 mm and < 0.01 rad, where a second QP only repeats it).

On a failed QP or a solve over the time budget the MPC falls back, never raises: the previous plan shifted by the
cycles since it was made ("fallback_shift"), else braking to rest with omega = 0 ("fallback_brake").

Pure: numpy/scipy/clarabel; elapsed time comes from an injected clock.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np

from cbfsac_cli.control.barrier import CRAWL_SPEED, Barrier, PointBarrier
from cbfsac_cli.control.mpc_model import (  # MPCParams and stage_weights: importable from here, as before
    MPCParams,
    aligned_reference_states,
    stage_weights,
)
from cbfsac_cli.control.mpc_qp import NU, NX, ClarabelQP, QPData, QPSolution
from cbfsac_cli.control.mpc_reference import Reference
from cbfsac_cli.control.unicycle import feasible_accel, linearise_dynamics, rollout
from cbfsac_cli.geometry.field import DistanceField, bounded_curvature, field_samples

MPCStatus = Literal["ok", "fallback_shift", "fallback_brake"]
#: The first stage's slack costs this many times the others': the rows share h(x_1), and with equal weights the
#: QP moved slack into the row the applied input must meet to ease the forecast rows (traced: "infeasible" cycles
#: at rest, where u = 0 meets it).
FIRST_ROW_WEIGHT = 1.0e3
SLACK_TOL = 1e-5  # [m or m/s]: slacks below this are interior-point round-off, not a violation


@dataclass(frozen=True)
class MPCInfo:
    """What one MPC cycle did.

    status: "ok" | "fallback_shift" | "fallback_brake"; reason: why it fell back ("" when ok).
    sqp_iterations: QPs solved successfully this cycle. qp_iterations: interior-point iterations summed.
    solve_time_ms: elapsed time of the cycle by the injected clock [ms] (None without a clock).
    states: (N+1, 4) predicted states; inputs: (N, 2) predicted inputs.
    h: (N+1,) ZCBF values at the predicted states [m] (NaN without a field); computed on first access (a
    diagnostic: the control loop never needs it, and it costs another field query per stage).
    field, barrier: what h is computed from (the cycle's field, None without one).
    slack_max: largest barrier slack (0 without the ZCBF); violated: slack_max > SLACK_TOL.
    slack_now: the slack of the first stage's row, the one the applied input u_0 must meet; above SLACK_TOL the
    cycle is infeasible and u_0 brakes (`violated_now`).
    fallback_count: fallbacks since reset().
    """

    status: MPCStatus
    reason: str
    sqp_iterations: int
    qp_iterations: int
    solve_time_ms: float | None
    states: np.ndarray
    inputs: np.ndarray
    slack_max: float
    violated: bool
    fallback_count: int
    field: DistanceField | None = None
    barrier: Barrier | None = None
    slack_now: float = 0.0

    @property
    def violated_now(self) -> bool:
        return self.slack_now > SLACK_TOL

    @functools.cached_property
    def h(self) -> np.ndarray:
        if self.field is None or self.barrier is None:
            return np.full(self.states.shape[0], np.nan)
        return self.barrier.linearise(self.states, self.field)[0]


# ----------------------------------------------------------------------------------------------- the controller
class TrackingMPC:
    """Receding-horizon tracking MPC with an optional ZCBF constraint at every stage (see module docstring)."""

    def __init__(self, params: MPCParams, barrier_cutoff: float | None = None) -> None:
        """barrier_cutoff: stages whose sampled d_o [m] is at or above this carry no barrier row (None: all do);
        set it below the ESDF's saturation (see _barrier_rows)."""
        if params.barrier_form == "continuous" and not isinstance(params.barrier, PointBarrier):
            raise ValueError(f"the continuous barrier rows need a barrier of the field at the robot's centre "
                             f"(zcbf.form braking or paper), not {params.barrier.name!r}: use mpc.barrier_form "
                             "= 'discrete'")
        self.params = params
        self.barrier_cutoff = barrier_cutoff
        self._qp = ClarabelQP(params.horizon, time_limit_s=params.time_budget_ms * 1e-3)
        self.reset()

    def reset(self) -> None:
        """Forget the previous plan (start of an episode) and the fallback count."""
        self._plan: tuple[np.ndarray, np.ndarray] | None = None
        self._plan_age = 0
        self._fallback_count = 0

    @property
    def fallback_count(self) -> int:
        return self._fallback_count

    def solve(
        self,
        x0: np.ndarray,
        ref: Reference,
        field: DistanceField | None,
        alpha: float | None,
        clock: Callable[[], float] | None = None,
    ) -> tuple[np.ndarray, MPCInfo]:
        """One control cycle: u0 = [a, omega] (2,) to apply now, and what the MPC did.

        x0: [x, y, theta, v] measured state. ref: reference at t0 + k dt, k = 0..N. field/alpha: the sensed
        distance field and the class-K parameter; alpha None means no ZCBF ("--cbf none"). clock: seconds,
        e.g. time.perf_counter, for the time budget and solve_time_ms.
        """
        start = clock() if clock is not None else 0.0
        x0 = np.asarray(x0, dtype=float)
        use_cbf = alpha is not None
        if use_cbf and field is None:
            raise ValueError("the ZCBF needs the sensed distance field: alpha given without one")
        ref_states = aligned_reference_states(ref, float(x0[2]))
        weights = stage_weights(self.params, ref_states[:, 2])
        x_lin, u_lin = self._initial_guess(x0, ref)
        best: QPSolution | None = None
        sqp_done, qp_iters, reason = 0, 0, ""
        for _ in range(self.params.sqp_iterations):
            data = self._qp_data(
                x0, ref_states, ref.inputs(), weights, x_lin, u_lin, field if use_cbf else None, alpha
            )
            sol = self._qp.solve(data)
            qp_iters += sol.iterations
            if not sol.ok:
                reason = f"QP {sol.status}"
                break
            best, sqp_done = sol, sqp_done + 1
            step = float(np.max(np.abs(sol.states[:, :3] - x_lin[:, :3])))  # x, y [m] and theta [rad]
            x_lin, u_lin = sol.states, sol.inputs
            if step <= self.params.sqp_step_tol or self._over_budget(clock, start):
                break
        if best is not None and self._over_budget(clock, start):
            best, reason = None, "time budget exceeded"
        if best is None:
            return self._fallback(x0, field, reason, sqp_done, qp_iters, clock, start)
        self._plan, self._plan_age = (best.states, best.inputs), 0
        slack_max = float(np.max(best.slacks)) if use_cbf else 0.0
        slack_now = float(best.slacks[0]) if use_cbf else 0.0
        u0 = best.inputs[0].copy()
        if slack_now > SLACK_TOL and float(x0[3]) > CRAWL_SPEED:
            # The applied input cannot meet the barrier: the slack-minimising QP then trades the shortfall
            # against everything else and may accelerate (traced: a = +3 m/s^2 at h < 0). Every form's h falls
            # with v (dh/dv <= 0 outside the obstacles), so brake instead and keep the QP's turn. Not at a crawl,
            # where braking would pin a robot that must drive out of the margin.
            u0[0] = feasible_accel(float(x0[3]), self.params.bounds.a_min, self.params.dt, self.params.bounds)
        info = MPCInfo(
            status="ok",
            reason="",
            sqp_iterations=sqp_done,
            qp_iterations=qp_iters,
            solve_time_ms=self._elapsed_ms(clock, start),
            states=best.states,
            inputs=best.inputs,
            slack_max=slack_max,
            violated=slack_max > SLACK_TOL,
            fallback_count=self._fallback_count,
            field=field,
            barrier=self.params.barrier,
            slack_now=slack_now,
        )
        return u0, info

    def first_qp(self, x0: np.ndarray, ref: Reference, field: DistanceField | None, alpha: float | None) -> QPData:
        """The QP that solve() would build first for this cycle (for checks against another solver)."""
        x0 = np.asarray(x0, dtype=float)
        ref_states = aligned_reference_states(ref, float(x0[2]))
        weights = stage_weights(self.params, ref_states[:, 2])
        x_lin, u_lin = self._initial_guess(x0, ref)
        use_cbf = field is not None and alpha is not None
        return self._qp_data(x0, ref_states, ref.inputs(), weights, x_lin, u_lin, field if use_cbf else None, alpha)

    # --------------------------------------------------------------------------------------- linearisation point
    def _initial_guess(self, x0: np.ndarray, ref: Reference) -> tuple[np.ndarray, np.ndarray]:
        """Previous plan's inputs shifted by the cycles since it was made (last input repeated), rolled out from
        x0; without a usable plan, the reference inputs rolled out from x0."""
        p, n = self.params, self.params.horizon
        shift = self._plan_age + 1
        if self._plan is None or shift >= n:
            return rollout(x0, ref.inputs(), p.dt, p.bounds)
        _, inputs = self._plan
        u_lin = np.vstack([inputs[shift:], np.repeat(inputs[-1:], shift, axis=0)])
        # Roll the shifted inputs out from the MEASURED x0 rather than splicing x0 onto the shifted states: with
        # the actuator lag and the barrier's hard braking/steering the executed motion leaves the old plan by
        # decimetres within a few cycles, and barrier rows linearised at states the robot can no longer reach
        # (h, grad d_o, the nearest obstacle all taken at the wrong place) bound the wrong motion: on cluttered
        # test worlds the splice made the plan chatter a = +-3 m/s^2 and cbf const collide on 12/12 worlds
        # (rollout: 4/12; with sqp_iterations = 2 as well, 10/12).
        return rollout(x0, u_lin, p.dt, p.bounds)

    def _qp_data(
        self,
        x0: np.ndarray,
        ref_states: np.ndarray,
        ref_inputs: np.ndarray,
        weights: np.ndarray,
        x_lin: np.ndarray,
        u_lin: np.ndarray,
        field: DistanceField | None,
        alpha: float | None,
    ) -> QPData:
        p, n = self.params, self.params.horizon
        dyn_a, dyn_b, dyn_c = linearise_dynamics(x_lin[:-1], u_lin, p.dt)
        bar_x, bar_xn, bar_u, rhs = np.zeros((n, NX)), np.zeros((n, NX)), np.zeros((n, NU)), -np.ones(n)
        if field is not None and alpha is not None:
            bar_x, bar_xn, bar_u, rhs = self._barrier_rows(x_lin, u_lin, field, alpha)
        return QPData(
            x0=x0,
            dyn_a=dyn_a,
            dyn_b=dyn_b,
            dyn_c=dyn_c,
            state_weight=weights,
            state_ref=ref_states,
            input_weight=np.asarray(p.p, dtype=float),
            input_ref=ref_inputs,
            bar_x=bar_x,
            bar_xn=bar_xn,
            bar_u=bar_u,
            bar_rhs=rhs,
            slack_weight=p.slack_weight,
            first_slack_weight=p.slack_weight * FIRST_ROW_WEIGHT,
            u_min=p.bounds.lower,
            u_max=p.bounds.upper,
            v_min=p.bounds.v_min,
            v_max=p.bounds.v_max,
        )

    def _barrier_rows(
        self, x_lin: np.ndarray, u_lin: np.ndarray, field: DistanceField, alpha: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(b_x, b_x', b_u, rhs) of the linearised barrier at every stage, in the chosen barrier form."""
        p, n = self.params, self.params.horizon
        bar_x, bar_xn, bar_u, rhs = np.zeros((n, NX)), np.zeros((n, NX)), np.zeros((n, NU)), np.zeros(n)
        cutoff = math.inf if self.barrier_cutoff is None else self.barrier_cutoff
        if p.barrier_form == "continuous":
            assert isinstance(p.barrier, PointBarrier)  # TrackingMPC.__init__ refuses the others
            d, grad, hess = field_samples(field, x_lin[:-1, :2])
            bar_x, bar_u, rhs = p.barrier.continuous_rows(x_lin[:-1], u_lin, d, grad, bounded_curvature(d, hess),
                                                          alpha)
            off = d >= cutoff
            bar_x[off], bar_u[off], rhs[off] = 0.0, 0.0, -1.0  # 0 + s_k >= -1: no row
            return bar_x, bar_xn, bar_u, rhs
        # discrete: h(x_{k+1}) - (1 - alpha dt) h(x_k) >= 0, each h linearised with its gradient (the rows also
        # need h(x_N)).
        h_lin, grad_lin, reach = p.barrier.linearise(x_lin, field)
        bar_x, bar_xn, rhs = p.barrier.discrete_rows(x_lin, h_lin, grad_lin, alpha, p.dt)
        off = np.maximum(reach[1:], reach[:-1]) >= cutoff  # either end in the saturation band: no row
        bar_x[off], bar_xn[off], rhs[off] = 0.0, 0.0, -1.0
        return bar_x, bar_xn, bar_u, rhs

    # --------------------------------------------------------------------------------------- fallback
    def _fallback(
        self,
        x0: np.ndarray,
        field: DistanceField | None,
        reason: str,
        sqp_done: int,
        qp_iters: int,
        clock: Callable[[], float] | None,
        start: float,
    ) -> tuple[np.ndarray, MPCInfo]:
        """Shifted previous plan while it lasts, else brake to rest; counted, never raises."""
        p, n = self.params, self.params.horizon
        self._fallback_count += 1
        status: MPCStatus = "fallback_brake"
        if self._plan is not None and self._plan_age + 1 < n:
            self._plan_age += 1
            states, inputs = self._plan
            pad = self._plan_age
            inputs = np.vstack([inputs[pad:], np.repeat(inputs[-1:], pad, axis=0)])
            states = np.vstack([states[pad:], np.repeat(states[-1:], pad, axis=0)])
            u0 = inputs[0].copy()
            u0[0] = feasible_accel(float(x0[3]), float(u0[0]), p.dt, p.bounds)
            status = "fallback_shift"
        else:
            self._plan = None
            brake = np.column_stack([np.full(n, p.bounds.a_min), np.zeros(n)])
            states, inputs = rollout(x0, brake, p.dt, p.bounds)
            u0 = inputs[0].copy()
        info = MPCInfo(
            status=status,
            reason=reason,
            sqp_iterations=sqp_done,
            qp_iterations=qp_iters,
            solve_time_ms=self._elapsed_ms(clock, start),
            states=states,
            inputs=inputs,
            slack_max=0.0,
            violated=False,
            fallback_count=self._fallback_count,
            field=field,
            barrier=self.params.barrier,
        )
        return u0, info

    def _over_budget(self, clock: Callable[[], float] | None, start: float) -> bool:
        return clock is not None and (clock() - start) * 1e3 > self.params.time_budget_ms

    @staticmethod
    def _elapsed_ms(clock: Callable[[], float] | None, start: float) -> float | None:
        return None if clock is None else (clock() - start) * 1e3
