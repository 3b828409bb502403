"""Where alpha(t) comes from each control cycle: no ZCBF, a constant, the hand schedule, or the SAC policy.

The episode loop only sees `AlphaSource.reset()` and `decide(s_t, dt)`; a new source (a schedule, a hand rule,
another learner) is one more class with the same two methods. "No ZCBF" has one spelling: alpha None.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from cbfsac_cli.control.alpha import HandSchedule
from cbfsac_cli.rl.alpha_update import AlphaBounds, alpha_dot_from_action, initial_alpha, step_alpha
from cbfsac_cli.rl.sac import SACAgent
from cbfsac_cli.runtime.episode.cycle import PolicyState


@dataclass(frozen=True)
class AlphaDecision:
    """One cycle's alpha. alpha: the value the controller uses now (None: no ZCBF); alpha_dot: the policy's
    rate [unit/s] (0 for fixed sources); action: the actor's unit action in [-1, 1]; alpha_unclipped: alpha
    before clipping to the bounds (for b(alpha))."""

    alpha: float | None
    alpha_dot: float = 0.0
    action: float = 0.0
    alpha_unclipped: float | None = None


class AlphaSource(Protocol):
    learns: bool  # True when the decisions are SAC actions worth logging as transitions

    def reset(self) -> float | None:
        """alpha(0) of a new episode (None: no ZCBF)."""
        ...

    def decide(self, s: PolicyState, dt: float) -> AlphaDecision:
        """alpha for this cycle given the paper's state s_t and the control period dt [s]."""
        ...


class NoZcbf:
    """No safety filter: the controller runs unfiltered (alpha None)."""

    learns = False

    def reset(self) -> None:
        return None

    def decide(self, s: PolicyState, dt: float) -> AlphaDecision:
        return AlphaDecision(alpha=None)


class ConstantAlpha:
    """The constant-alpha baseline (paper: 4.0 /s for PD, 0.5 for the MPC)."""

    learns = False

    def __init__(self, value: float) -> None:
        if not value > 0.0:
            raise ValueError(f"alpha must be positive, got {value}")
        self.value = float(value)

    def reset(self) -> float:
        return self.value

    def decide(self, s: PolicyState, dt: float) -> AlphaDecision:
        return AlphaDecision(alpha=self.value, alpha_unclipped=self.value)


class ScheduledAlpha:
    """The hand schedule (`--cbf schedule`): alpha a fixed function of what the robot senses (d_o, v, h)."""

    learns = False

    def __init__(self, schedule: HandSchedule) -> None:
        self.schedule = schedule

    def reset(self) -> float:
        return self.schedule.alpha_far

    def decide(self, s: PolicyState, dt: float) -> AlphaDecision:
        alpha = self.schedule.value(s.d_o, s.v, s.h)
        return AlphaDecision(alpha=alpha, alpha_unclipped=alpha)


class IntegratedAlpha:
    """alpha(t) = alpha(0) + sum alpha_dot dt (eq:alpha_update), clipped to the bounds, from unit actions in
    [-1, 1] given one per cycle: the part of the SAC source that any agent (or a Gymnasium caller) drives."""

    learns = True

    def __init__(self, bounds: AlphaBounds) -> None:
        self.bounds = bounds
        self._alpha = initial_alpha(bounds)

    def reset(self) -> float:
        self._alpha = initial_alpha(self.bounds)
        return self._alpha

    def apply(self, action: float, dt: float) -> AlphaDecision:
        """The decision for unit action `action` held for dt [s]."""
        alpha_dot = float(alpha_dot_from_action(action, self.bounds))
        step = step_alpha(self._alpha, alpha_dot, dt, self.bounds)
        self._alpha = step.alpha
        return AlphaDecision(alpha=step.alpha, alpha_dot=alpha_dot, action=action,
                             alpha_unclipped=step.alpha_unclipped)


class SacAlpha(IntegratedAlpha):
    """The SAC policy's alpha: the actor's action each cycle, integrated (IntegratedAlpha).

    explore: sample the stochastic policy (collection); otherwise its mean (evaluation).
    agent None with explore: uniform random unit actions (a `--policy random` warm-up), drawn from `rng`.
    """

    def __init__(self, agent: SACAgent | None, bounds: AlphaBounds, explore: bool, rng: np.random.Generator) -> None:
        if agent is None and not explore:
            raise ValueError("a random policy only makes sense for collection (explore=True)")
        super().__init__(bounds)
        self.agent, self.explore, self.rng = agent, explore, rng

    def decide(self, s: PolicyState, dt: float) -> AlphaDecision:
        if self.agent is None:
            action = float(self.rng.uniform(-1.0, 1.0))
        else:
            action = float(self.agent.act(s.as_array(), deterministic=not self.explore)[0])
        return self.apply(action, dt)
