"""The one-step certificate: the input applied this control period meets the discrete-time ZCBF
h(x_k+1) >= (1 - alpha dt) h(x_k) on the prediction model (eq:unicycle_dynamics, one midpoint step).

The PD's ZCBF-QP row (pd.barrier_form = "discrete") and the MPC's certified first input (mpc.certify_first_input)
both end here. h is read on the stopping path, so it is concave in a (the path grows as v^2) and a turn bends the
path across other obstacles: a tangent of the condition read away from the answer can overstate what the step
allows. Every answer is therefore checked on the model, and moved toward the nearest of a few braking inputs
that meet it where it misses; the cycle is infeasible only where none does.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from cbfsac_cli.control.barrier import Barrier
from cbfsac_cli.control.qp_filter import FilterInfo, QPFilter
from cbfsac_cli.control.unicycle import InputBounds, clip_input
from cbfsac_cli.control.zcbf import ZcbfRow
from cbfsac_cli.geometry.field import DistanceField

#: Linearisations of the condition per cycle, then bisections toward a braking input where the answer still
#: misses it on the prediction model (to 2^-8 of the way).
LINEARISATIONS = 2
BISECTIONS = 8
#: [m]: an input that misses the target by less than this meets it (round-off: a robot at rest on the boundary,
#: turning, was otherwise infeasible on alternate cycles, 233 in one episode, each short by < 1e-7 m; at rest
#: outside C the simulator's v of about -1e-5 m/s made standing still miss "h must not fall" by 1-5e-6 m, 537
#: cycles of one MPC episode at alpha 0.3).
TOLERANCE = 1e-5
#: Bisections answered by one batched query of the model (2^4 - 1 = 15 inputs): a query costs ~76 us for one
#: input, ~117 us for 15 and ~830 us for 255 (the capsule, 7 points a state), so two of 15 beat eight of one.
BATCH_LEVELS = 4


@dataclass(frozen=True)
class OneStepCertificate:
    """barrier: the h(x) in force; filter: the ZCBF-QP solving one linearised row; dt: control period [s]."""

    barrier: Barrier
    filter: QPFilter
    dt: float

    def target(self, h_now: float, alpha: float, v: float) -> float:
        """The least h(x_k+1) [m] allowed from h(x_k) = h_now at speed v [m/s], alpha [1/s]."""
        return self.barrier.one_step_target(h_now, alpha, v, self.dt)

    def h_after(self, x: np.ndarray, u: np.ndarray, field: DistanceField) -> np.ndarray | float:
        return self.barrier.h_after(x, u, field, self.dt)

    def certify(self, x: np.ndarray, h_now: float, field: DistanceField, u_desired: np.ndarray, alpha: float,
                box: InputBounds) -> tuple[np.ndarray, FilterInfo]:
        """(u, info) nearest u_desired [a, omega] within `box` meeting the condition at x [x, y, theta, v] with
        h(x) = h_now [m]. The row is linearised at the box-clipped u_desired and, where the filter moved the
        input, once more at its answer; info.constraint is the row at the applied input on the model,
        (h(x_k+1) - target) / dt [m/s]."""
        target = self.target(h_now, alpha, float(x[3]))
        u_lin = clip_input(u_desired, box)
        for k in range(LINEARISATIONS):
            lf, lg = self.barrier.one_step_condition(x, u_lin, field, target, self.dt)
            u, info = self.filter.certify(u_desired, ZcbfRow(lf, lg), box)
            if not info.intervened:
                if k == 0:
                    return u, info  # read at the applied input itself: the linearised row is the model's
                # A tangent read at the last answer passes u_desired: only the model can say (traced: world 42,
                # alpha 2, full throttle applied unchecked took h from 0.02 to -0.19 in one step).
                break
            u_lin = u
        margin = float(self.h_after(x, u, field)) - target
        if not info.infeasible and margin >= 0.0:
            return u, dataclasses.replace(info, constraint=margin / self.dt)
        return self._toward_braking(x, field, u_desired, u, target, box, info)

    def _toward_braking(self, x: np.ndarray, field: DistanceField, u_desired: np.ndarray, u: np.ndarray,
                        target: float, box: InputBounds, info: FilterInfo) -> tuple[np.ndarray, FilterInfo]:
        """The least move from the answer u toward the braking input nearest u_desired that meets the target."""
        a_stop = box.a_min
        candidates = np.array([[a_stop, u[1]], [a_stop, 0.0], [a_stop, box.omega_max], [a_stop, -box.omega_max],
                               [min(max(0.0, a_stop), box.a_max), 0.0]])
        margins = self.h_after(x, candidates, field) - target
        meets = margins >= -TOLERANCE
        if not meets.any():
            best = int(np.argmax(margins))
            return candidates[best], dataclasses.replace(info, infeasible=True, constraint=margins[best] / self.dt)
        nearest = np.flatnonzero(meets)[int(np.argmin(np.sum((candidates[meets] - u_desired) ** 2, axis=1)))]
        safe, margin = candidates[nearest], float(margins[nearest])
        lo, hi = 0.0, 1.0  # fraction of the way from the answer to `safe`: hi meets the target
        for levels in _bisection_rounds():
            # The midpoints the next `levels` bisections can visit are the 2^levels - 1 dyadic fractions inside
            # [lo, hi]: one batched model query for all, then the bisection reads its own. The same inputs and
            # values as one query per step (a row's arithmetic does not depend on the batch:
            # tests/unit/test_one_step.py), in 2 queries of 15 rows instead of 8 of one (BATCH_LEVELS).
            n = 2**levels
            fractions = lo + (hi - lo) * np.arange(1, n) / n  # exact: dyadic
            tried_all = self.h_after(x, u + fractions[:, None] * (safe - u), field) - target
            for _ in range(levels):
                mid = 0.5 * (lo + hi)
                tried = float(tried_all[int(np.searchsorted(fractions, mid))])
                if tried >= -TOLERANCE:
                    hi, margin = mid, tried
                else:
                    lo = mid
        return u + hi * (safe - u), dataclasses.replace(info, intervened=True, infeasible=False,
                                                        constraint=margin / self.dt)


def _bisection_rounds() -> list[int]:
    """BISECTIONS split into rounds of at most BATCH_LEVELS bisections, each one batched model query."""
    full, rest = divmod(BISECTIONS, BATCH_LEVELS)
    return [BATCH_LEVELS] * full + ([rest] if rest else [])
