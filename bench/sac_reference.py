"""The plain SAC update, kept as the reference the package's fast one is measured and tested against.

This is SACAgent's update as it stood before issue 13: two separate Linear-ReLU critic modules and their
deep-copied targets, torch's default (for-loop) Adam, requires_grad toggled off the critics for the actor
step, and a Python loop of lerp_ for the Polyak average. Same losses, same hyper-parameters, same seeds:
under one seed it draws the same initial weights and the same update noise as the package's SACAgent, so
`bench/sac.py` times both on one batch and `tests/unit/test_rl_sac.py` checks that one update of each
yields the same losses and weights. Not part of the package; no I/O.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Iterator
from contextlib import contextmanager

import torch
from torch import nn
from torch.nn import functional as F

from cbfsac_cli.rl.networks import Actor
from cbfsac_cli.rl.sac import Batch, SACParams, _child_seeds
from cbfsac_cli.rl.state import StateNormalisation, StateNormaliser


def mlp(in_dim: int, hidden_sizes: tuple[int, ...]) -> nn.Sequential:
    """Linear-ReLU stack, out-of-place ReLUs as before issue 13."""
    layers: list[nn.Module] = []
    for width in hidden_sizes:
        layers += [nn.Linear(in_dim, width), nn.ReLU()]
        in_dim = width
    return nn.Sequential(*layers)


class QNetwork(nn.Module):
    """One critic Q_phi(s, a) -> (batch,), the pre-issue-13 module (its state_dict is a /1 checkpoint's qf1)."""

    def __init__(self, obs_dim: int, act_dim: int, hidden_sizes: tuple[int, ...]) -> None:
        super().__init__()
        self.trunk = mlp(obs_dim + act_dim, hidden_sizes)
        self.head = nn.Linear(hidden_sizes[-1], 1)

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.head(self.trunk(torch.cat([obs, action], dim=-1))).squeeze(-1)


@contextmanager
def frozen(*modules: nn.Module) -> Iterator[None]:
    """Stop gradients into the modules' parameters (the actor step needs dQ/da, not dQ/dphi)."""
    params = [p for m in modules for p in m.parameters()]
    for p in params:
        p.requires_grad_(False)
    try:
        yield
    finally:
        for p in params:
            p.requires_grad_(True)


class ReferenceSAC:
    """Actor, twin critics qf1 / qf2 with targets, temperature and their optimisers, the plain way."""

    def __init__(self, obs_dim: int, act_dim: int, params: SACParams, seed: int,
                 normalisation: StateNormalisation | None = None) -> None:
        self.obs_dim, self.act_dim, self.params = obs_dim, act_dim, params
        init_seed, update_seed, _ = _child_seeds(seed)
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(init_seed)
            self.actor = Actor(obs_dim, act_dim, params.hidden_sizes)
            for module in self.actor.trunk:  # the package's actor, with the out-of-place ReLUs of before
                if isinstance(module, nn.ReLU):
                    module.inplace = False
            self.qf1 = QNetwork(obs_dim, act_dim, params.hidden_sizes)
            self.qf2 = QNetwork(obs_dim, act_dim, params.hidden_sizes)
        self.qf1_target, self.qf2_target = copy.deepcopy(self.qf1), copy.deepcopy(self.qf2)
        for p in [*self.qf1_target.parameters(), *self.qf2_target.parameters()]:
            p.requires_grad_(False)
        self.normaliser = StateNormaliser(normalisation, obs_dim)
        self.log_beta = torch.tensor(math.log(params.initial_beta), requires_grad=True)
        self.actor_optimizer = torch.optim.Adam(self.actor.parameters(), lr=params.lr)
        self.q_optimizer = torch.optim.Adam([*self.qf1.parameters(), *self.qf2.parameters()], lr=params.lr)
        self.beta_optimizer = torch.optim.Adam([self.log_beta], lr=params.lr)
        self.update_generator = torch.Generator().manual_seed(update_seed)

    def _as_tensors(self, batch: Batch) -> Batch:
        def t(x: object) -> torch.Tensor:
            return torch.as_tensor(x, dtype=torch.float32)

        return Batch(s=self.normaliser(t(batch.s).reshape(-1, self.obs_dim)),
                     a=t(batch.a).reshape(-1, self.act_dim), r=t(batch.r).reshape(-1),
                     s_next=self.normaliser(t(batch.s_next).reshape(-1, self.obs_dim)),
                     done=t(batch.done).reshape(-1))

    @torch.no_grad()
    def td_target(self, r: torch.Tensor, s_next: torch.Tensor, done: torch.Tensor,
                  beta: torch.Tensor) -> torch.Tensor:
        a_next, log_prob_next = self.actor.sample(s_next, self.update_generator)
        q_next = torch.min(self.qf1_target(s_next, a_next), self.qf2_target(s_next, a_next))
        return r + self.params.gamma * (1.0 - done) * (q_next - beta * log_prob_next)

    def update(self, batch: Batch) -> dict[str, float]:
        s, a, r, s_next, done = self._as_tensors(batch)
        beta = self.log_beta.detach().exp()

        y = self.td_target(r, s_next, done, beta)
        q1, q2 = self.qf1(s, a), self.qf2(s, a)
        qf1_loss, qf2_loss = F.mse_loss(q1, y), F.mse_loss(q2, y)
        self.q_optimizer.zero_grad(set_to_none=True)
        (qf1_loss + qf2_loss).backward()
        self.q_optimizer.step()

        a_pi, log_prob = self.actor.sample(s, self.update_generator)
        with frozen(self.qf1, self.qf2):
            q_pi = torch.min(self.qf1(s, a_pi), self.qf2(s, a_pi))
        actor_loss = (beta * log_prob - q_pi).mean()
        self.actor_optimizer.zero_grad(set_to_none=True)
        actor_loss.backward()
        self.actor_optimizer.step()

        beta_loss = (-self.log_beta.exp() * (log_prob.detach() + self.params.target_entropy)).mean()
        self.beta_optimizer.zero_grad(set_to_none=True)
        beta_loss.backward()
        self.beta_optimizer.step()

        with torch.no_grad():
            for net, target in ((self.qf1, self.qf1_target), (self.qf2, self.qf2_target)):
                for source, dest in zip(net.parameters(), target.parameters(), strict=True):
                    dest.lerp_(source, self.params.tau)
        return {"qf1_loss": qf1_loss.item(), "qf2_loss": qf2_loss.item(), "qf1_mean": q1.mean().item(),
                "actor_loss": actor_loss.item(), "beta_loss": beta_loss.item(), "beta": float(beta),
                "entropy": -log_prob.mean().item()}
