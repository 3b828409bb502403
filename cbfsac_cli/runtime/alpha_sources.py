"""Where alpha(t) comes from each control cycle: none (no ZCBF), a constant, the hand schedule, or the SAC policy.

The episode runner only sees `AlphaSchedule.decide(s_t)`; adding a new source (a schedule, a hand-tuned rule,
another learner) means writing one more class with the same two methods.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from cbfsac_cli.control.alpha import AlphaSource, ConstantAlpha, ContactTimeSchedule, NoCBF
from cbfsac_cli.rl.alpha_update import AlphaBounds, alpha_dot_from_action, initial_alpha, step_alpha
from cbfsac_cli.rl.sac import SACAgent


@dataclass(frozen=True)
class AlphaDecision:
    """One cycle's alpha. alpha: the value the controller uses now (None: no ZCBF); alpha_dot: the policy's
    rate [unit/s] (0 for fixed sources); action: the actor's unit action in [-1, 1]; alpha_unclipped: alpha
    before clipping to the bounds (for b(alpha))."""

    alpha: float | None
    alpha_dot: float = 0.0
    action: float = 0.0
    alpha_unclipped: float | None = None


class AlphaSchedule(Protocol):
    learns: bool  # True when the decisions are SAC actions worth logging as transitions

    def reset(self) -> float | None:
        """alpha(0) of a new episode (None: no ZCBF)."""
        ...

    def decide(self, s: np.ndarray, dt: float) -> AlphaDecision:
        """alpha for this cycle given the paper's state s_t (9,) and the control period dt [s]."""
        ...


class FixedAlpha:
    """No ZCBF (value None), the constant-alpha baseline, or a fixed rule of the state (`schedule`)."""

    learns = False

    def __init__(self, value: float | None, schedule: ContactTimeSchedule | None = None) -> None:
        self._source: AlphaSource = (schedule if schedule is not None else NoCBF() if value is None
                                     else ConstantAlpha(value))

    def reset(self) -> float | None:
        alpha = self._source.reset()
        return alpha if self._source.enabled else None

    def decide(self, s: np.ndarray, dt: float) -> AlphaDecision:
        if not self._source.enabled:
            return AlphaDecision(alpha=None)
        alpha = self._source.alpha(s, dt)
        return AlphaDecision(alpha=alpha, alpha_unclipped=alpha)


class SacAlpha:
    """alpha(t) = alpha(0) + sum alpha_dot dt (eq:alpha_update), alpha_dot from the actor, clipped to the bounds.

    explore: sample the stochastic policy (collection); otherwise its mean (evaluation).
    agent None with explore: uniform random unit actions (a `--policy random` warm-up), drawn from `rng`.
    """

    learns = True

    def __init__(self, agent: SACAgent | None, bounds: AlphaBounds, explore: bool, rng: np.random.Generator) -> None:
        if agent is None and not explore:
            raise ValueError("a random policy only makes sense for collection (explore=True)")
        self.agent, self.bounds, self.explore, self.rng = agent, bounds, explore, rng
        self._alpha = initial_alpha(bounds)

    def reset(self) -> float:
        self._alpha = initial_alpha(self.bounds)
        return self._alpha

    def decide(self, s: np.ndarray, dt: float) -> AlphaDecision:
        if self.agent is None:
            action = float(self.rng.uniform(-1.0, 1.0))
        else:
            action = float(self.agent.act(s, deterministic=not self.explore)[0])
        alpha_dot = float(alpha_dot_from_action(action, self.bounds))
        step = step_alpha(self._alpha, alpha_dot, dt, self.bounds)
        self._alpha = step.alpha
        return AlphaDecision(alpha=step.alpha, alpha_dot=alpha_dot, action=action,
                             alpha_unclipped=step.alpha_unclipped)
