"""The SAC state vector s_t (paper, Sec. V-C) and the ONE place where it is normalised for the networks.

s = [theta, v, a, omega, d_o, gamma_d, rho, alpha, h]

    theta    heading [rad], wrapped to [-pi, pi)
    v        forward speed [m/s]
    a        desired linear acceleration of the controller, u_Lambda[0] [m/s^2]
    omega    desired angular velocity of the controller, u_Lambda[1] [rad/s]
    d_o      distance to the nearest sensed obstacle (ESDF) [m]
    gamma_d  heading to the closest obstacle, atan2(dd_o/dy, dd_o/dx) [rad]
    rho      progress t*/T_r along the current trajectory [-], in [0, 1]
    alpha    current class-K gain of the ZCBF [controller's unit]
    h        ZCBF value h(x) of the shipped barrier [m] (zcbf.form: the stopping form on the capsule footprint
             by default; eq:h_func_def with `--set zcbf.form=paper`: docs/barrier-forms.md)

Replay rows keep the RAW physical values (the store's REAL columns are named as STATE_FIELDS); the agent
normalises inside, so a checkpoint carries its own normalisation and old rows stay valid if it changes.

Normalisation (every dim lands in [-1, 1]; the dimension count stays 9):

    theta, gamma_d   x / pi                                   (already in [-pi, pi]; with relative_bearing
                                                               gamma_d is first taken as gamma_d - theta)
    v, a, omega      clip(x, -x_max, x_max) / x_max
    d_o              clip(d_o, 0, d_max) mapped affinely to [-1, 1]
    rho              clip(rho, 0, 1) mapped affinely to [-1, 1]
    alpha            clip(alpha, alpha_min, alpha_max) mapped affinely to [-1, 1]
    h                tanh(h / h_scale)                         (h is unbounded and signed)

Every rule is "clip to [lo, hi], subtract centre, divide by half_range, optionally tanh", so one small torch
module (`StateNormaliser`) does it for training, acting and the TorchScript export alike.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from cbfsac_cli.geometry.angles import wrap_angle
from cbfsac_cli.modes import STATE_DIM, STATE_FIELDS

_THETA, _GAMMA_D = STATE_FIELDS.index("theta"), STATE_FIELDS.index("gamma_d")


def build_state(
    theta: float,
    v: float,
    a: float,
    omega: float,
    d_o: float,
    grad_d_o: np.ndarray,
    rho: float,
    alpha: float,
    h: float,
) -> np.ndarray:
    """The raw state s_t (9,) float64 in STATE_FIELDS order; units as in the module docstring.

    grad_d_o: (2,) [dd_o/dx, dd_o/dy] [-]; gamma_d = atan2(dd_o/dy, dd_o/dx) (0 where the gradient vanishes).
    """
    grad = np.asarray(grad_d_o, dtype=np.float64).reshape(2)
    gamma_d = math.atan2(float(grad[1]), float(grad[0]))
    values = (float(wrap_angle(theta)), v, a, omega, d_o, gamma_d, rho, alpha, h)
    state = np.array(values, dtype=np.float64)
    if not np.all(np.isfinite(state)):
        raise ValueError(f"non-finite state component: {dict(zip(STATE_FIELDS, values, strict=True))}")
    return state


@dataclass(frozen=True)
class StateNormalisation:
    """Physical ranges that scale s_t for the networks (see the module docstring for the rules).

    v_max: speed scale [m/s]; a_max: acceleration scale [m/s^2]; omega_max: turn-rate scale [rad/s];
    d_max: distance beyond which d_o counts as "far" [m]; alpha_min / alpha_max: the controller's alpha bounds
    [controller's unit]; h_scale: ZCBF value at which tanh(h / h_scale) reaches 0.76 [m].
    """

    v_max: float
    a_max: float
    omega_max: float
    d_max: float
    alpha_min: float
    alpha_max: float
    h_scale: float
    relative_bearing: bool

    def __post_init__(self) -> None:
        positive = {"v_max": self.v_max, "a_max": self.a_max, "omega_max": self.omega_max,
                    "d_max": self.d_max, "h_scale": self.h_scale}
        for name, value in positive.items():
            if not value > 0.0:
                raise ValueError(f"StateNormalisation.{name} must be > 0, got {value}")
        if not self.alpha_max > self.alpha_min:
            raise ValueError(f"alpha_max ({self.alpha_max}) must exceed alpha_min ({self.alpha_min})")

    def to_dict(self) -> dict[str, float | bool]:
        return {k: v if isinstance(v, bool) else float(v) for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> StateNormalisation:
        """From to_dict's output; a checkpoint written before relative_bearing existed reads the paper's form."""
        data = {"relative_bearing": False, **data}
        return cls(**{k: bool(v) if k == "relative_bearing" else float(v) for k, v in data.items()})

    def rules(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Per-dim (lo, hi, centre, half_range, squash) arrays in STATE_FIELDS order."""
        inf = math.inf
        d_half = 0.5 * self.d_max
        alpha_centre = 0.5 * (self.alpha_max + self.alpha_min)
        alpha_half = 0.5 * (self.alpha_max - self.alpha_min)
        # (lo, hi, centre, half_range, squash) per field
        table = {
            "theta": (-math.pi, math.pi, 0.0, math.pi, False),
            "v": (-self.v_max, self.v_max, 0.0, self.v_max, False),
            "a": (-self.a_max, self.a_max, 0.0, self.a_max, False),
            "omega": (-self.omega_max, self.omega_max, 0.0, self.omega_max, False),
            "d_o": (0.0, self.d_max, d_half, d_half, False),
            "gamma_d": (-math.pi, math.pi, 0.0, math.pi, False),
            "rho": (0.0, 1.0, 0.5, 0.5, False),
            "alpha": (self.alpha_min, self.alpha_max, alpha_centre, alpha_half, False),
            "h": (-inf, inf, 0.0, self.h_scale, True),
        }
        rows = [table[name] for name in STATE_FIELDS]
        lo, hi, centre, half, squash = (np.array(col) for col in zip(*rows, strict=True))
        return lo, hi, centre, half, squash.astype(bool)


class StateNormaliser(nn.Module):
    """z = clip(s, lo, hi); z = (z - centre) / half_range; tanh where squash. Identity when built empty.
    With relative_bearing the gamma_d entry is first replaced by gamma_d - theta wrapped to [-pi, pi): where
    the nearest obstacle lies seen from the robot, which the absolute angles only give as a difference the
    networks would have to learn (the store keeps both raw angles either way).

    TorchScript-able, so the exported actor carries the exact same rule.
    """

    def __init__(self, normalisation: StateNormalisation | None, obs_dim: int) -> None:
        super().__init__()
        if normalisation is None:
            lo = np.full(obs_dim, -math.inf)
            hi = np.full(obs_dim, math.inf)
            centre, half, squash = np.zeros(obs_dim), np.ones(obs_dim), np.zeros(obs_dim, dtype=bool)
        else:
            if obs_dim != STATE_DIM:
                raise ValueError(f"StateNormalisation needs the {STATE_DIM}-dim state, not obs_dim={obs_dim}")
            lo, hi, centre, half, squash = normalisation.rules()
        self.relative_bearing = normalisation is not None and normalisation.relative_bearing
        self.register_buffer("lo", torch.as_tensor(lo, dtype=torch.float32))
        self.register_buffer("hi", torch.as_tensor(hi, dtype=torch.float32))
        self.register_buffer("centre", torch.as_tensor(centre, dtype=torch.float32))
        self.register_buffer("half_range", torch.as_tensor(half, dtype=torch.float32))
        self.register_buffer("squash", torch.as_tensor(squash, dtype=torch.bool))

    def forward(self, s: torch.Tensor) -> torch.Tensor:
        if self.relative_bearing:
            bearing = torch.remainder(s[..., _GAMMA_D] - s[..., _THETA] + math.pi, 2.0 * math.pi) - math.pi
            s = torch.cat([s[..., :_GAMMA_D], bearing.unsqueeze(-1), s[..., _GAMMA_D + 1:]], dim=-1)
        z = (torch.clamp(s, self.lo, self.hi) - self.centre) / self.half_range
        return torch.where(self.squash, torch.tanh(z), z)


def normalise_state(s: np.ndarray, normalisation: StateNormalisation) -> np.ndarray:
    """Raw states (..., 9) -> what the networks see (..., 9) float32 (for inspection and plots)."""
    module = StateNormaliser(normalisation, STATE_DIM)
    with torch.no_grad():
        return module(torch.as_tensor(np.asarray(s), dtype=torch.float32)).numpy()
