"""The ZCBF condition as one row in the input plane u = [a, omega] [m/s^2, rad/s]: every controller's barrier
constraint is formed here, from h, its Lie derivatives and the class-K rate.

    lf + lg . u + rate h >= 0,   i.e. the half-plane lg . u >= c with c = -(lf + rate h).

Continuous form (paper eq:cbf_qp, pd.barrier_form = "continuous"): lf = L_f h [m/s], lg = L_g h [s, m/rad],
h [m] and rate = alpha_e's slope at h (control.barrier.Barrier.rate) [1/s]. One-step form (control.one_step):
lf and lg are the finite differences of h(x_k+1) - target over one period (Barrier.one_step_condition), the
class-K part already inside the target, so h = rate = 0. The MPC's stage rows are the same discrete condition
over its horizon (Barrier.discrete_rows), in the state as well as the input.

"No ZCBF" is `alpha is None` throughout the controllers (control.interface.Controller.act); which controllers
have one at all is modes.has_zcbf.

Pure: numpy only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ZcbfRow:
    """lf [m/s], lg (2,) [s, m/rad], h [m], rate [1/s]: the condition lf + lg . u + rate h >= 0 (module doc)."""

    lf: float
    lg: np.ndarray
    h: float = 0.0
    rate: float = 0.0

    @classmethod
    def continuous(cls, lf: float, lg: np.ndarray, h: float, rate: float) -> ZcbfRow:
        """eq:cbf_qp's row at one state: L_f h, L_g h, h and the class-K slope there."""
        return cls(float(lf), np.asarray(lg, dtype=float), float(h), float(rate))

    @property
    def c(self) -> float:
        """The half-plane's offset: the row holds where lg . u >= c [m/s]."""
        return -(self.lf + self.rate * self.h)

    def value(self, u: np.ndarray) -> float:
        """lf + lg . u + rate h at the input u (2,) [m/s]: >= 0 where the condition holds."""
        return self.lf + float(self.lg @ u) + self.rate * self.h
