"""The action alpha_dot and the alpha(t) update of eq:alpha_update, discretised per control cycle.

The actor emits a unit action in [-1, 1] (tanh-squashed). `rescale_action` is the ONLY place that maps it
to physical units; training, acting, the reward and the TorchScript export all go through it.

    alpha_dot_k     = rescale_action(a_k, alpha_dot_min, alpha_dot_max)      [controller's alpha unit / s]
    alpha_{k+1}^raw = alpha_k + alpha_dot_k * dt                              (forward Euler of the integral)
    alpha_{k+1}     = clip(alpha_{k+1}^raw, alpha_min, alpha_max);  alpha_0 = alpha_max (paper, Sec. V-B)

The raw value is kept because the reward's b(alpha) penalises updates that would leave the bounds.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any, NamedTuple, TypeVar

import numpy as np

if TYPE_CHECKING:  # torch only for the type: an episode without SAC never imports it (1.1 s per process)
    import torch

ArrayLike = TypeVar("ArrayLike", float, np.ndarray, "torch.Tensor")


@dataclass(frozen=True)
class AlphaBounds:
    """Bounds on the ZCBF class-K gain and on its rate.

    alpha_min, alpha_max: [alpha^-, alpha^+] (paper: MPC [0.025, 0.5], PD [1.5, 8.0]) [controller's unit].
    alpha_dot_min, alpha_dot_max: range of the action alpha_dot [controller's unit / s] (shipped: MPC +-3.9 /s,
    PD +-3.0 /s; the paper's MPC +-0.3 /s in configs/paper.toml).
    """

    alpha_min: float
    alpha_max: float
    alpha_dot_min: float
    alpha_dot_max: float

    def __post_init__(self) -> None:
        if not self.alpha_max > self.alpha_min:
            raise ValueError(f"alpha_max ({self.alpha_max}) must exceed alpha_min ({self.alpha_min})")
        if not self.alpha_dot_max > self.alpha_dot_min:
            raise ValueError(
                f"alpha_dot_max ({self.alpha_dot_max}) must exceed alpha_dot_min ({self.alpha_dot_min})"
            )

    def to_dict(self) -> dict[str, float]:
        return {k: float(v) for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> AlphaBounds:
        return cls(**{k: float(v) for k, v in data.items()})


def action_scale_offset(low: float, high: float) -> tuple[float, float]:
    """(scale, offset) with physical = scale * unit + offset, mapping [-1, 1] onto [low, high]."""
    return 0.5 * (high - low), 0.5 * (high + low)


def rescale_action(action: ArrayLike, low: float, high: float) -> ArrayLike:
    """Unit action in [-1, 1] -> physical value in [low, high] (works on floats, arrays and tensors)."""
    scale, offset = action_scale_offset(low, high)
    return action * scale + offset


def unscale_action(value: ArrayLike, low: float, high: float) -> ArrayLike:
    """Inverse of `rescale_action`: a physical value in [low, high] -> unit action in [-1, 1]."""
    scale, offset = action_scale_offset(low, high)
    return (value - offset) / scale


def alpha_dot_from_action(action: ArrayLike, bounds: AlphaBounds) -> ArrayLike:
    """The actor's unit action -> alpha_dot [controller's unit / s]."""
    return rescale_action(action, bounds.alpha_dot_min, bounds.alpha_dot_max)


def action_from_alpha_dot(alpha_dot: ArrayLike, bounds: AlphaBounds) -> ArrayLike:
    """alpha_dot [controller's unit / s] -> the actor's unit action (to train on logged alpha_dot)."""
    return unscale_action(alpha_dot, bounds.alpha_dot_min, bounds.alpha_dot_max)


def initial_alpha(bounds: AlphaBounds) -> float:
    """alpha(0) = alpha^+: start unconservative, as in the paper (Sec. V-B)."""
    return bounds.alpha_max


class AlphaStep(NamedTuple):
    """One alpha update: the value before clipping (for b(alpha)) and the value the controller uses."""

    alpha_unclipped: float
    alpha: float


def step_alpha(alpha: float, alpha_dot: float, dt: float, bounds: AlphaBounds) -> AlphaStep:
    """alpha_{k+1} from alpha_k [unit], alpha_dot_k [unit/s] and the control period dt [s]."""
    if not dt > 0.0:
        raise ValueError(f"dt must be > 0 s, got {dt}")
    raw = float(alpha) + float(alpha_dot) * float(dt)
    return AlphaStep(alpha_unclipped=raw, alpha=min(max(raw, bounds.alpha_min), bounds.alpha_max))
