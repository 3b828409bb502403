"""The hand schedule of the ZCBF's class-K gain alpha (`--cbf schedule`): alpha a fixed function of what the
robot senses. The runtime's alpha sources (runtime.episode.alpha_sources) hold it beside no ZCBF, the constant and SAC.

Pure: standard library only.
"""

from __future__ import annotations

import math


class HandSchedule:
    """The hand schedule (`--cbf schedule`): alpha from what the robot senses, q in [0, 1],

        alpha(q) = alpha_near (alpha_far / alpha_near) ^ q

    geometric between alpha_near (q = 0, caution) and alpha_far (q = 1), because alpha's useful range spans decades.
    on = "contact_time": q = clip(tau / time_far, 0, 1), tau = (d_o - r_v) / max(v, v_floor) [s] the time to
    contact (d_o, v of the paper's state): fast and close is cautious, slow or far is not.
    on = "h": q = clip(h / h_far, 0, 1), h the barrier's own value [m], the clearance the footprint keeps
    after braking: caution wherever the margin is thin, whatever the speed (a robot creeping toward a gap is slow,
    so its time to contact is long, and the far alpha lets it into the gap's mouth, where it wedges).
    Three parameters (zcbf.<controller>.schedule_*) and the choice of q.
    """

    #: [m/s]: speeds below this count as this, so a robot at rest has a finite, large tau.
    v_floor = 0.05

    def __init__(self, alpha_near: float, alpha_far: float, time_far: float, r_v: float, on: str,
                 h_far: float) -> None:
        if not (alpha_near > 0.0 and alpha_far > 0.0 and time_far > 0.0 and h_far > 0.0):
            raise ValueError("schedule alphas, time_far and h_far must be positive")
        if on not in ("contact_time", "h"):
            raise ValueError(f"unknown schedule input {on!r} (known: contact_time, h)")
        self.alpha_near, self.alpha_far = float(alpha_near), float(alpha_far)
        self.time_far, self.r_v, self.on, self.h_far = float(time_far), float(r_v), on, float(h_far)

    def value(self, d_o: float, v: float, h: float = math.nan) -> float:
        """alpha [1/s] at distance d_o [m] to the nearest sensed obstacle, speed v [m/s] and barrier value h [m]."""
        if self.on == "h":
            frac = min(max(h, 0.0) / self.h_far, 1.0) if math.isfinite(h) else 1.0
        else:
            frac = min(max(d_o - self.r_v, 0.0) / max(v, self.v_floor) / self.time_far, 1.0)
        return self.alpha_near * (self.alpha_far / self.alpha_near) ** frac
