"""The stopping form's per-state arithmetic, compiled (numba): the points its h reads d_o at, and the soft
minimum and gradient from the field's samples there (control/barrier.py StoppingBarrier.linearise).

The same operations in the same order as the numpy expressions they replaced, so the same values on a machine
whose numpy takes exp, log, cos and sin from the C library (checked in tests/unit/test_barrier.py against the
numpy form, and by scripts/episode_fingerprint.py): row sums follow numpy's pairwise summation (`row_sum`),
a mean is that sum over the count, numpy's maximum keeps -0.0 against 0.0. The barrier asks for one or a
horizon of states several times a cycle, where numpy's ~30 calls on (n, K) arrays cost ~80 us a call against
~40 us for the field's samples in between (docs/performance.md).

Pure: numpy and numba only. Units: metres, seconds, radians.
"""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def row_sum(a: np.ndarray) -> float:  # pragma: no cover - compiled
    """sum(a) for a 1-D contiguous float64 array as numpy's add.reduce adds it: in order below 8 elements, in
    8 interleaved partial sums up to 128, halves beyond."""
    n = a.shape[0]
    if n < 8:
        total = 0.0
        for i in range(n):
            total += a[i]
        return total
    if n <= 128:
        r0, r1, r2, r3, r4, r5, r6, r7 = a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7]
        i = 8
        while i < n - n % 8:
            r0 += a[i]
            r1 += a[i + 1]
            r2 += a[i + 2]
            r3 += a[i + 3]
            r4 += a[i + 4]
            r5 += a[i + 5]
            r6 += a[i + 6]
            r7 += a[i + 7]
            i += 8
        total = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
        while i < n:
            total += a[i]
            i += 1
        return total
    half = n // 2
    half -= half % 8
    return row_sum(a[:half]) + row_sum(a[half:])


@numba.njit(cache=True, nogil=True)
def stopping_points(x: np.ndarray, s: np.ndarray, half_length: float, reaction_time: float,
                    a_brake: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """For states x (n, 4): the points (n K, 2) [m] at fractions s (K,) of the path from the capsule's rear end
    to its front end at the stop, their signed distances ahead of the centre reach (n, K) [m], cos and sin of
    the headings (n,), and dL/dv (n,) [s] of the stopping distance L(v) = v t_r + v^2 / (2 a_b), v > 0."""
    n, k = x.shape[0], s.shape[0]
    points = np.empty((n * k, 2))
    reach = np.empty((n, k))
    cos_t, sin_t, dlength = np.empty(n), np.empty(n), np.empty(n)
    for r in range(n):
        c, sn = math.cos(x[r, 2]), math.sin(x[r, 2])
        v = x[r, 3]
        ahead = v if (v >= 0.0 or math.isnan(v)) else 0.0  # numpy's maximum(v, 0.0)
        length = ahead * reaction_time + ahead * ahead / (2.0 * a_brake)
        dlength[r] = reaction_time + ahead / a_brake if v > 0.0 else 0.0
        cos_t[r], sin_t[r] = c, sn
        for i in range(k):
            t = s[i] * (length + 2.0 * half_length) - half_length if half_length > 0.0 else s[i] * length
            reach[r, i] = t
            points[r * k + i, 0] = x[r, 0] + t * c
            points[r * k + i, 1] = x[r, 1] + t * sn
    return points, reach, cos_t, sin_t, dlength


@numba.njit(cache=True, nogil=True)
def softmin_h(d: np.ndarray, grad: np.ndarray, reach: np.ndarray, cos_t: np.ndarray, sin_t: np.ndarray,
              dlength: np.ndarray, s: np.ndarray, tau: float,
              r_v: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """h (n,) [m], its gradient (n, 4) in (x, y, theta, v) and the least clearance (n,) [m] from d_o (n K,) and
    grad d_o (n K, 2) at the points of `stopping_points`: h = least - tau log(mean exp(-(d - least) / tau)) - r_v,
    its gradient through the soft minimum's weights."""
    n, k = reach.shape
    h, least, grad_h = np.empty(n), np.empty(n), np.empty((n, 4))
    z, w, terms = np.empty(k), np.empty(k), np.empty((4, k))
    for r in range(n):
        row = d[r * k:(r + 1) * k]
        low = row[0]
        for i in range(1, k):
            low = min(low, row[i])
        for i in range(k):
            z[i] = math.exp(-(row[i] - low) / tau)
        total = row_sum(z)
        for i in range(k):
            w[i] = z[i] / total
        least[r] = low
        h[r] = low - tau * math.log(total / k) - r_v
        c, sn = cos_t[r], sin_t[r]
        for i in range(k):
            gx, gy = grad[r * k + i, 0], grad[r * k + i, 1]
            along = gx * c + gy * sn
            across = gy * c - gx * sn
            terms[0, i] = w[i] * gx
            terms[1, i] = w[i] * gy
            terms[2, i] = w[i] * reach[r, i] * across
            terms[3, i] = w[i] * s[i] * along
        grad_h[r, 0] = row_sum(terms[0])
        grad_h[r, 1] = row_sum(terms[1])
        grad_h[r, 2] = row_sum(terms[2])
        grad_h[r, 3] = dlength[r] * row_sum(terms[3])
    return h, grad_h, least
