"""SAC networks: a tanh-Gaussian actor pi_theta and a Q-function Q_phi. No optimisation here (see sac.py).

Inputs are already normalised (rl/state.py); actions live in [-1, 1] (rl/alpha_update.py rescales them).
"""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn import functional as F

# log_std is clamped so std stays in [e^-20, e^2]: an unbounded log_std makes the entropy term blow up
# early in training (the usual SB3 bounds).
LOG_STD_MIN: float = -20.0
LOG_STD_MAX: float = 2.0
_LOG_SQRT_2PI: float = 0.5 * math.log(2.0 * math.pi)


def mlp(in_dim: int, hidden_sizes: tuple[int, ...]) -> nn.Sequential:
    """Linear-ReLU stack in_dim -> hidden_sizes[-1] (the caller adds its own head)."""
    layers: list[nn.Module] = []
    for width in hidden_sizes:
        layers += [nn.Linear(in_dim, width), nn.ReLU()]
        in_dim = width
    return nn.Sequential(*layers)


def squash_log_prob_correction(u: torch.Tensor) -> torch.Tensor:
    """log(1 - tanh(u)^2) summed over action dims, in the stable form 2 (log 2 - u - softplus(-2u))."""
    return (2.0 * (math.log(2.0) - u - F.softplus(-2.0 * u))).sum(dim=-1)


class Actor(nn.Module):
    """pi_theta(a | s): a = tanh(u), u ~ N(mean(s), std(s)^2), so a lies in (-1, 1)^act_dim."""

    def __init__(self, obs_dim: int, act_dim: int, hidden_sizes: tuple[int, ...]) -> None:
        super().__init__()
        self.trunk = mlp(obs_dim, hidden_sizes)
        self.mean_head = nn.Linear(hidden_sizes[-1], act_dim)
        self.log_std_head = nn.Linear(hidden_sizes[-1], act_dim)

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(mean, log_std) of the pre-squash Gaussian, log_std clamped to [LOG_STD_MIN, LOG_STD_MAX]."""
        features = self.trunk(obs)
        log_std = torch.clamp(self.log_std_head(features), LOG_STD_MIN, LOG_STD_MAX)
        return self.mean_head(features), log_std

    def deterministic(self, obs: torch.Tensor) -> torch.Tensor:
        """The evaluation action tanh(mean(s))."""
        return torch.tanh(self.mean_head(self.trunk(obs)))

    def sample(
        self, obs: torch.Tensor, generator: torch.Generator | None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Reparameterised sample a = tanh(mean + std eps) and its log-probability log pi(a|s) (batch,)."""
        mean, log_std = self(obs)
        std = log_std.exp()
        eps = torch.randn(mean.shape, generator=generator, dtype=mean.dtype, device=mean.device)
        u = mean + std * eps
        # Gaussian log-density of u, then the change of variables a = tanh(u):
        # log pi(a|s) = log N(u; mean, std) - sum_i log(1 - tanh(u_i)^2)
        gaussian_log_prob = (-0.5 * eps.pow(2) - log_std - _LOG_SQRT_2PI).sum(dim=-1)
        log_prob = gaussian_log_prob - squash_log_prob_correction(u)
        return torch.tanh(u), log_prob


class QNetwork(nn.Module):
    """Q_phi(s, a) -> (batch,)."""

    def __init__(self, obs_dim: int, act_dim: int, hidden_sizes: tuple[int, ...]) -> None:
        super().__init__()
        self.trunk = mlp(obs_dim + act_dim, hidden_sizes)
        self.head = nn.Linear(hidden_sizes[-1], 1)

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.head(self.trunk(torch.cat([obs, action], dim=-1))).squeeze(-1)
