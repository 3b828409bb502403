"""The tracking MPC's parameters, prediction model and cost weights (paper VI-A); the controller is control.mpc.

Prediction model: the second-order unicycle (eq:unicycle_dynamics) discretised with the midpoint rule
    p_{k+1} = p_k + dt (v_k + a_k dt/2) e(theta_k + omega_k dt/2),  theta_{k+1} = theta_k + omega_k dt,
    v_{k+1} = v_k + a_k dt,
exact for straight motion at constant a and second-order accurate on arcs (forward Euler cuts corners at 1.8 rad/s).

Cost weights: `stage_weights` folds Q and M, on the state augmented with the tracking errors y_e and theta_e,
onto x (the cost itself is stated in control.mpc).

Pure: numpy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from cbfsac_cli.control.barrier import Barrier
from cbfsac_cli.control.mpc_qp import NX
from cbfsac_cli.control.mpc_reference import Reference
from cbfsac_cli.control.unicycle import InputBounds

BarrierForm = Literal["discrete", "continuous"]


@dataclass(frozen=True)
class MPCParams:
    """Everything the tracking MPC needs (no defaults here: they live in configs/default.toml).

    horizon: N prediction steps [-]. dt: sampling time [s].
    q, m: stage / terminal weights on [x, y, theta, v, y_e, theta_e] [1/m^2, 1/m^2, 1/rad^2, s^2/m^2, 1/m^2, 1/rad^2].
    p: input weights on [a - a_r, omega - omega_r] [s^4/m^2, s^2/rad^2].
    bounds: input box and speed range. barrier: the ZCBF h(x) (control.barrier, built once from config).
    barrier_form: "discrete" or "continuous", alpha in 1/s for both; see control.mpc's docstring.
    sqp_iterations: most linearisations per cycle [-]. sqp_step_tol: fewer when a QP's plan lies within this of
    the point it was linearised at, in position [m] and heading [rad] at every stage (relinearising there changes
    the plan by the square of that). time_budget_ms: over this the cycle falls back [ms].
    slack_weight: w_s, penalty on the barrier slack [-] (not the progress rho of the state).
    """

    horizon: int
    dt: float
    q: tuple[float, float, float, float, float, float]
    p: tuple[float, float]
    m: tuple[float, float, float, float, float, float]
    bounds: InputBounds
    barrier: Barrier
    barrier_form: BarrierForm
    sqp_iterations: int
    sqp_step_tol: float
    time_budget_ms: float
    slack_weight: float


# ----------------------------------------------------------------------------------------------- cost
def stage_weights(params: MPCParams, theta_r: np.ndarray) -> np.ndarray:
    """(N+1, 4, 4) W_k: Q (k = 1..N-1) or M (k = N) on [x, y, theta, v, y_e, theta_e] folded onto x; W_0 = 0.

    y_e = n_r . (p - r) adds w_ye n_r n_r^T to the position block; theta_e = theta - theta_r adds to theta's weight.
    """
    n = params.horizon
    weights = np.array([params.q] * (n - 1) + [params.m], dtype=float)  # rows k = 1..N
    normal = np.column_stack([-np.sin(theta_r[1:]), np.cos(theta_r[1:])])
    w = np.zeros((n + 1, NX, NX))
    w[1:, 0, 0], w[1:, 1, 1] = weights[:, 0], weights[:, 1]
    w[1:, :2, :2] += weights[:, 4, None, None] * np.einsum("ki,kj->kij", normal, normal)
    w[1:, 2, 2] = weights[:, 2] + weights[:, 5]
    w[1:, 3, 3] = weights[:, 3]
    return w


def aligned_reference_states(ref: Reference, theta0: float) -> np.ndarray:
    """(N+1, 4) reference states with theta_r shifted by a multiple of 2 pi to lie within pi of theta0 at k=0."""
    states = ref.states()
    states[:, 2] += 2.0 * math.pi * round((theta0 - states[0, 2]) / (2.0 * math.pi))
    return states
