"""The ZCBF of the paper (eq:h_func_def) for the second-order unicycle, and its Lie derivatives.

h(x) = (d_o(x, y) - r_v) exp(grad d_o(x, y) . e_theta - v d1),  e_theta = [cos theta, sin theta].

State x = [x, y, theta, v] [m, m, rad, m/s]; u = [a, omega]. The derivatives of h need the distance field's
gradient AND Hessian, because h itself contains grad d_o. All functions take the field sample at (x, y) so the
caller queries the ESDF once per cycle.

Pure: numpy only.
"""

from __future__ import annotations

import math

import numpy as np

from cbfsac_cli.geometry.field import FieldSample


def _parts(x: np.ndarray, sample: FieldSample, r_v: float, d1: float) -> tuple[float, float, np.ndarray]:
    """(d_o - r_v [m], exp(...) [-], e_theta (2,)) shared by h and its derivatives."""
    e_theta = np.array([math.cos(x[2]), math.sin(x[2])])
    margin = float(sample.d) - r_v
    expo = math.exp(float(sample.grad @ e_theta) - float(x[3]) * d1)
    return margin, expo, e_theta


def h(x: np.ndarray, sample: FieldSample, r_v: float, d1: float) -> float:
    """ZCBF value h(x) [m]; r_v: robot circumscribing radius [m]; d1: speed weight [s/m], v d1 in (0, 1)."""
    margin, expo, _ = _parts(x, sample, r_v, d1)
    return margin * expo


def grad_h(x: np.ndarray, sample: FieldSample, r_v: float, d1: float) -> np.ndarray:
    """dh/dx (4,) = [dh/dx [-], dh/dy [-], dh/dtheta [m/rad], dh/dv [s]].

    d/dp of (d - r_v) e^phi = e^phi (grad d + (d - r_v) H e_theta), since d phi/dp = H e_theta.
    """
    margin, expo, e_theta = _parts(x, sample, r_v, d1)
    e_perp = np.array([-e_theta[1], e_theta[0]])  # d e_theta / d theta
    grad = np.asarray(sample.grad, dtype=float)
    hess = np.asarray(sample.hess, dtype=float)
    d_pos = expo * (grad + margin * (hess @ e_theta))
    d_theta = margin * expo * float(grad @ e_perp)
    d_v = -margin * expo * d1
    return np.array([d_pos[0], d_pos[1], d_theta, d_v])


def h_batch(x: np.ndarray, d: np.ndarray, grad: np.ndarray, r_v: float, d1: float) -> np.ndarray:
    """h at n states x (n, 4) from field values d (n,) [m] and gradients grad (n, 2) [-] -> (n,) [m]."""
    expo = np.exp(grad[:, 0] * np.cos(x[:, 2]) + grad[:, 1] * np.sin(x[:, 2]) - x[:, 3] * d1)
    return (d - r_v) * expo


def grad_h_columns(cos_t: np.ndarray, sin_t: np.ndarray, v: np.ndarray, margin: np.ndarray, gx: np.ndarray,
                   gy: np.ndarray, hxx: np.ndarray, hxy: np.ndarray, hyx: np.ndarray, hyy: np.ndarray,
                   d1: float) -> list[np.ndarray]:
    """grad_h on 1-D columns (n,): cos / sin theta, v, margin = d_o - r_v, grad d_o (gx, gy) and its Hessian;
    returns [dh/dx, dh/dy, dh/dtheta, dh/dv]. Callers that already hold columns skip stacking (n, 4) arrays."""
    expo = np.exp(gx * cos_t + gy * sin_t - v * d1)
    me = margin * expo
    return [expo * gx + me * (hxx * cos_t + hxy * sin_t), expo * gy + me * (hyx * cos_t + hyy * sin_t),
            me * (gy * cos_t - gx * sin_t), -me * d1]


def grad_h_batch(x: np.ndarray, d: np.ndarray, grad: np.ndarray, hess: np.ndarray, r_v: float,
                 d1: float) -> np.ndarray:
    """grad_h at n states at once: x (n, 4), d (n,), grad (n, 2), hess (n, 2, 2) -> (n, 4) (same formulas)."""
    return np.stack(grad_h_columns(np.cos(x[:, 2]), np.sin(x[:, 2]), x[:, 3], d - r_v, grad[:, 0], grad[:, 1],
                                   hess[:, 0, 0], hess[:, 0, 1], hess[:, 1, 0], hess[:, 1, 1], d1), axis=1)


def lie_derivatives(x: np.ndarray, sample: FieldSample, r_v: float, d1: float) -> tuple[float, np.ndarray]:
    """(L_f h [m/s], L_g h (2,) ordered [a, omega] [s, m/rad]) along eq:unicycle_dynamics.

    f = [v e_theta, 0, 0] gives L_f h = v e^phi (grad d . e_theta + (d - r_v) e_theta^T H e_theta);
    g routes a -> v and omega -> theta, so L_g h = [dh/dv, dh/dtheta].
    """
    dh = grad_h(x, sample, r_v, d1)
    v = float(x[3])
    lf = v * (dh[0] * math.cos(x[2]) + dh[1] * math.sin(x[2]))
    lg = np.array([dh[3], dh[2]])
    return float(lf), lg
