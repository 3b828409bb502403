"""SAC networks: a tanh-Gaussian actor pi_theta and the twin Q-functions Q_phi1, Q_phi2. No optimisation here
(see sac.py).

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
    """Linear-ReLU stack in_dim -> hidden_sizes[-1] (the caller adds its own head). The ReLUs work in place on
    their Linear's fresh output (which Linear's backward does not need): one allocation less per layer."""
    layers: list[nn.Module] = []
    for width in hidden_sizes:
        layers += [nn.Linear(in_dim, width), nn.ReLU(inplace=True)]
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


class TwinQNetwork(nn.Module):
    """The twin critics Q_phi1, Q_phi2 as one module: (obs, action) -> (2, batch).

    Layer l of critic j is weight{l}[j] (in, out) and bias{l}[j] (1, out): the critics' weights are stacked on
    a leading critic axis, so the optimiser and the Polyak average see 2 L tensors instead of 4 L. The forward
    pass runs each critic's layers as plain matrix products on views of the stacked tensors: one batched
    product per layer (baddbmm) made the update ~10 % slower here (bench/sac.py), its backward copying the
    (2, B, 256) activations and doing the head's (B x 1) x (1 x 256) input gradient as a slow batched product
    (torch.profiler). Mathematically it is two independent ReLU MLPs; nothing is shared between
    the critics but the input.
    """

    def __init__(self, obs_dim: int, act_dim: int, hidden_sizes: tuple[int, ...], n_critics: int = 2) -> None:
        super().__init__()
        self.n_critics = n_critics
        widths = (obs_dim + act_dim, *hidden_sizes, 1)
        # nn.Linear's own initialisation, critic by critic and layer by layer: under one seed the weights are the
        # ones two separate Linear-ReLU critics (the pre-issue-13 layout) would have drawn.
        critics = [[nn.Linear(n_in, n_out) for n_in, n_out in zip(widths[:-1], widths[1:], strict=True)]
                   for _ in range(n_critics)]
        self.n_layers = len(widths) - 1
        for layer in range(self.n_layers):
            weight = torch.stack([c[layer].weight.detach().t() for c in critics]).contiguous()
            bias = torch.stack([c[layer].bias.detach()[None, :] for c in critics]).contiguous()
            self.register_parameter(f"weight{layer}", nn.Parameter(weight))
            self.register_parameter(f"bias{layer}", nn.Parameter(bias))

    def layers(self) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """(weight (n_critics, in, out), bias (n_critics, 1, out)) per layer, input first."""
        return [(getattr(self, f"weight{k}"), getattr(self, f"bias{k}")) for k in range(self.n_layers)]

    def forward(self, obs: torch.Tensor, action: torch.Tensor, detached: bool = False) -> torch.Tensor:
        """Q_j(s, a) for every critic j: (n_critics, batch).

        detached: the weights as constants, for the actor step (it needs dQ/da, not dQ/dphi): autograd then
        computes no weight gradients, and nothing toggles requires_grad on the parameters.
        """
        x = torch.cat([obs, action], dim=-1)
        tensors = [(w.detach(), b.detach()) if detached else (w, b) for w, b in self.layers()]
        layers = [(w.unbind(0), b.unbind(0)) for w, b in tensors]  # views, critic by critic
        q = []
        for j in range(self.n_critics):
            h = x
            for k, (weight, bias) in enumerate(layers):
                h = torch.addmm(bias[j], h, weight[j])
                if k < self.n_layers - 1:
                    h = h.relu_()  # in place: addmm's backward needs its inputs, not its output
            q.append(h)
        return torch.stack(q).squeeze(-1)

    def critic_state_dict(self, j: int) -> dict[str, torch.Tensor]:
        """Critic j's weights (copies) in the layout of a single Linear-ReLU critic (`trunk.{2k}.weight` (out, in),
        ..., `head.weight`): what checkpoints before the twin layout held as qf1 / qf2."""
        tensors: list[torch.Tensor] = []
        for weight, bias in self.layers():
            tensors += [weight[j].detach().t().contiguous(), bias[j, 0].detach().clone()]
        return dict(zip(single_critic_keys(self.n_layers), tensors, strict=True))


def twin_keys(n_layers: int) -> list[str]:
    """TwinQNetwork's state_dict keys, in `single_critic_keys` order (weight0, bias0, weight1, ...)."""
    return [f"{kind}{k}" for k in range(n_layers) for kind in ("weight", "bias")]


def single_critic_keys(n_layers: int) -> list[str]:
    """state_dict keys of one Linear-ReLU critic (trunk = Linear, ReLU, ..., then head), weight before bias."""
    names = [f"trunk.{2 * k}" for k in range(n_layers - 1)] + ["head"]
    return [f"{name}.{kind}" for name in names for kind in ("weight", "bias")]


def stack_critic_tensors(per_critic: list[list[torch.Tensor]]) -> list[torch.Tensor]:
    """Tensors of single critics, in `single_critic_keys` order (weight (out, in), bias (out,)), stacked into
    TwinQNetwork's parameter order (weight (n, in, out), bias (n, 1, out)). Also maps Adam's moments, which
    have their parameter's shape."""
    stacked: list[torch.Tensor] = []
    for k in range(len(per_critic[0])):
        parts = [tensors[k] for tensors in per_critic]
        if k % 2 == 0:  # weight (out, in) -> (in, out)
            stacked.append(torch.stack([t.t() for t in parts]).contiguous())
        else:  # bias (out,) -> (1, out)
            stacked.append(torch.stack([t[None, :] for t in parts]).contiguous())
    return stacked
