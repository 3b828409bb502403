"""Soft Actor-Critic (Haarnoja et al. 2019) with twin critics, target networks and an automatic temperature.

Losses (eq:sac_loss_functions), with beta the entropy temperature (named beta, not alpha, because alpha is
the ZCBF gain this policy tunes):

    y          = r + gamma (1 - d) [min_j Q_targ_j(s', a') - beta log pi(a'|s')],   a' ~ pi(.|s')
    qf{i}_loss = mean (Q_i(s, a) - y)^2
    actor_loss = mean [beta log pi(a~|s) - min_j Q_j(s, a~)],                       a~ ~ pi(.|s)
    beta_loss  = mean [-beta (log pi(a~|s) + target_entropy)]

d marks a TERMINAL next state only (collision, goal). A timeout is a truncation: log it with d = 0 so the
critic bootstraps.

States enter RAW (physical units, rl/state.py); the agent normalises them with its own StateNormaliser, so
a checkpoint carries its normalisation. Actions are unit actions in [-1, 1]; rl/alpha_update.py maps them
to alpha_dot.

Speed without a change to the algorithm (issue 13; bench/sac.py times it against bench/sac_reference.py, the
plain two-module form, and tests/unit/test_rl_sac.py checks that one update of each gives the same losses
and weights): both critics are one TwinQNetwork (stacked weights: one optimiser tensor per layer) and so are
their targets; Adam runs fused (one kernel per step over all tensors; foreach where torch lacks the fused CPU
kernel); the Polyak average is one torch._foreach_lerp_; the actor step reads the critics' weights detached
instead of toggling requires_grad; ReLUs work in place; beta's gradient is written directly (beta_loss is its
own derivative in log beta). Most of what remains is the 16 (B x 256) x (256 x 256) matrix products every
form of the update needs (bench/sac.py prints their cost as the floor).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass
from typing import Any, NamedTuple

import numpy as np
import torch

from cbfsac_cli.errors import PolicyBlobError
from cbfsac_cli.rl import serialize
from cbfsac_cli.rl.alpha_update import AlphaBounds
from cbfsac_cli.rl.networks import Actor, TwinQNetwork, single_critic_keys, stack_critic_tensors, twin_keys
from cbfsac_cli.rl.state import StateNormalisation, StateNormaliser

TensorLike = np.ndarray | torch.Tensor


class Batch(NamedTuple):
    """A mini-batch of transitions zeta = (s, a, r, s_next, done); numpy arrays or tensors.

    s, s_next: (B, obs_dim) raw states; a: (B, act_dim) unit actions in [-1, 1]; r: (B,) rewards;
    done: (B,) 1.0 where s_next is terminal (collision or goal), 0.0 otherwise (including timeouts).
    """

    s: TensorLike
    a: TensorLike
    r: TensorLike
    s_next: TensorLike
    done: TensorLike


@dataclass(frozen=True)
class SACParams:
    """SAC hyper-parameters (paper/DESIGN values: (256, 256), 3e-4, 0.99, 0.005, -dim(A), 1.0).

    hidden_sizes: widths of the actor's and each critic's hidden layers [-].
    lr: Adam learning rate of actor, critics and temperature [-].
    gamma: discount per control cycle [-], in (0, 1].
    tau: Polyak factor of the target critics per update [-], in (0, 1].
    target_entropy: entropy the temperature steers towards [nats]; the usual choice is -act_dim.
    initial_beta: entropy temperature before training [-], > 0.
    """

    hidden_sizes: tuple[int, ...]
    lr: float
    gamma: float
    tau: float
    target_entropy: float
    initial_beta: float

    def __post_init__(self) -> None:
        if not self.hidden_sizes or min(self.hidden_sizes) < 1:
            raise ValueError(f"hidden_sizes must be positive widths, got {self.hidden_sizes}")
        if not 0.0 < self.gamma <= 1.0 or not 0.0 < self.tau <= 1.0:
            raise ValueError(f"gamma and tau must lie in (0, 1], got {self.gamma}, {self.tau}")
        if not self.lr > 0.0 or not self.initial_beta > 0.0:
            raise ValueError(f"lr and initial_beta must be > 0, got {self.lr}, {self.initial_beta}")

    def to_dict(self) -> dict[str, Any]:
        data = asdict(self)
        data["hidden_sizes"] = list(self.hidden_sizes)
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SACParams:
        return cls(**{**data, "hidden_sizes": tuple(int(w) for w in data["hidden_sizes"])})


def polyak_update(params: Sequence[torch.Tensor], target_params: Sequence[torch.Tensor], tau: float) -> None:
    """In place: target <- (1 - tau) target + tau source, for each pair (tau = 1 copies); one foreach call."""
    with torch.no_grad():
        torch._foreach_lerp_(list(target_params), list(params), tau)


def adam(params: Iterable[torch.Tensor], lr: float) -> torch.optim.Adam:
    """Adam with torch's defaults but fused (one kernel over all tensors: 0.25 vs 0.72 ms per critic step
    here); foreach where this torch has no fused CPU kernel (fused Adam on CPU came with torch 2.4)."""
    params = list(params)
    try:
        return torch.optim.Adam(params, lr=lr, fused=True)
    except (RuntimeError, ValueError):
        return torch.optim.Adam(params, lr=lr, foreach=True)


def load_optimizer(optimizer: torch.optim.Optimizer, state: dict[str, Any]) -> None:
    """optimizer.load_state_dict(state), keeping this optimizer's own implementation flags (fused, foreach):
    load_state_dict takes them from the saved groups, so a checkpoint written by the for-loop Adam of
    earlier versions would otherwise switch the fused one back."""
    flags = [{k: g.get(k) for k in ("fused", "foreach")} for g in optimizer.param_groups]
    groups = [{**saved, **own} for saved, own in zip(state["param_groups"], flags, strict=True)]
    optimizer.load_state_dict({**state, "param_groups": groups})


def _child_seeds(seed: int) -> tuple[int, int, int]:
    """Independent seeds for weight init, update noise and acting noise, derived from one seed."""
    init, update, act = np.random.SeedSequence(seed).generate_state(3, dtype=np.uint32)
    return int(init), int(update), int(act)


#: The parts of a checkpoint acting needs (SACAgent.acting_blob); the critics, targets, optimisers and update RNG
#: only serve further training.
ACTING_KEYS = ("obs_dim", "act_dim", "params", "seed", "normalisation", "alpha_bounds", "n_updates", "actor",
               "log_beta", "act_generator")


class SACAgent:
    """Actor, twin critics with targets, temperature and their optimisers; see the module docstring."""

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        params: SACParams,
        seed: int | None = None,
        *,
        normalisation: StateNormalisation | None = None,
        alpha_bounds: AlphaBounds | None = None,
    ) -> None:
        self.obs_dim, self.act_dim, self.params = obs_dim, act_dim, params
        # No seed: draw one from OS entropy (never the clock), and keep it so the run can be repeated.
        self.seed = int(np.random.SeedSequence().generate_state(1)[0]) if seed is None else int(seed)
        self.normalisation, self.alpha_bounds = normalisation, alpha_bounds
        self.n_updates = 0
        self.trainable = True  # False when loaded from an acting-only checkpoint (see ACTING_KEYS)
        init_seed, update_seed, act_seed = _child_seeds(self.seed)
        with torch.random.fork_rng(devices=[]):  # scoped: the global torch RNG is left untouched
            torch.manual_seed(init_seed)
            self.actor = Actor(obs_dim, act_dim, params.hidden_sizes)
            self.critic = TwinQNetwork(obs_dim, act_dim, params.hidden_sizes)  # Q_phi1, Q_phi2
        self.critic_target = copy.deepcopy(self.critic)  # Q_targ_1, Q_targ_2
        self.critic_target.requires_grad_(False)
        self.normaliser = StateNormaliser(normalisation, obs_dim)
        self.log_beta = torch.tensor(math.log(params.initial_beta), requires_grad=True)
        self.actor_optimizer = adam(self.actor.parameters(), params.lr)
        self.q_optimizer = adam(self.critic.parameters(), params.lr)
        self.beta_optimizer = adam([self.log_beta], params.lr)
        self.update_generator = torch.Generator().manual_seed(update_seed)
        self.act_generator = torch.Generator().manual_seed(act_seed)

    @property
    def beta(self) -> float:
        """Current entropy temperature [-]."""
        return float(self.log_beta.detach().exp())

    def act(self, obs: np.ndarray, deterministic: bool) -> np.ndarray:
        """Unit action(s) in [-1, 1]: obs (obs_dim,) -> (act_dim,), or (B, obs_dim) -> (B, act_dim).

        deterministic: tanh(mean) for evaluation and deployment; otherwise a sample for exploration.
        """
        x = torch.as_tensor(np.asarray(obs), dtype=torch.float32)
        single = x.ndim == 1
        with torch.inference_mode():  # cheaper than no_grad for the per-cycle call
            z = self.normaliser(x.unsqueeze(0) if single else x)
            if deterministic:
                action = self.actor.deterministic(z)
            else:
                action, _ = self.actor.sample(z, self.act_generator)
        out = action.numpy()
        return out[0] if single else out

    def _as_tensors(self, batch: Batch) -> Batch:
        def t(x: TensorLike) -> torch.Tensor:
            return torch.as_tensor(x, dtype=torch.float32)

        s = t(batch.s).reshape(-1, self.obs_dim)
        return Batch(
            s=self.normaliser(s),
            a=t(batch.a).reshape(-1, self.act_dim),
            r=t(batch.r).reshape(-1),
            s_next=self.normaliser(t(batch.s_next).reshape(-1, self.obs_dim)),
            done=t(batch.done).reshape(-1),
        )

    @torch.no_grad()
    def td_target(
        self, r: torch.Tensor, s_next: torch.Tensor, done: torch.Tensor, beta: torch.Tensor
    ) -> torch.Tensor:
        """y = r + gamma (1 - done) [min_j Q_targ_j(s', a') - beta log pi(a'|s')]; s_next normalised."""
        a_next, log_prob_next = self.actor.sample(s_next, self.update_generator)
        q_next = self.critic_target(s_next, a_next).amin(dim=0)
        return r + self.params.gamma * (1.0 - done) * (q_next - beta * log_prob_next)

    def update(self, batch: Batch) -> dict[str, float]:
        """One gradient step on critics, actor and temperature, then the target update. Returns the losses."""
        if not self.trainable:
            raise RuntimeError("this agent was loaded from an acting-only checkpoint: it cannot be trained")
        s, a, r, s_next, done = self._as_tensors(batch)
        beta = self.log_beta.detach().exp()

        y = self.td_target(r, s_next, done, beta)
        q = self.critic(s, a)  # (2, B)
        qf_losses = (q - y).pow(2).mean(dim=1)  # qf{i}_loss, the mean squared TD error of critic i
        self.q_optimizer.zero_grad(set_to_none=True)
        qf_losses.sum().backward()
        self.q_optimizer.step()

        a_pi, log_prob = self.actor.sample(s, self.update_generator)
        q_pi = self.critic(s, a_pi, detached=True).amin(dim=0)  # the critics just updated, as constants
        actor_loss = (beta * log_prob - q_pi).mean()
        self.actor_optimizer.zero_grad(set_to_none=True)
        actor_loss.backward()
        self.actor_optimizer.step()

        # beta_loss = mean[-e^log_beta (log pi + target_entropy)] is its own derivative in log_beta: no graph needed.
        beta_loss = -(beta * (log_prob.detach() + self.params.target_entropy).mean())
        self.log_beta.grad = beta_loss.clone()
        self.beta_optimizer.step()

        polyak_update(list(self.critic.parameters()), list(self.critic_target.parameters()), self.params.tau)
        self.n_updates += 1
        figures = torch.stack([qf_losses[0], qf_losses[1], q[0].mean(), actor_loss, beta_loss, beta,
                               -log_prob.mean()]).detach().tolist()  # one conversion instead of seven .item()
        return dict(zip(("qf1_loss", "qf2_loss", "qf1_mean", "actor_loss", "beta_loss", "beta", "entropy"),
                        figures, strict=True))

    def checkpoint(self) -> dict[str, Any]:
        """Everything needed to resume training exactly: weights, targets, optimisers, temperature, RNGs.

        The tensors are the live ones (not copies): serialise before the next update.
        """
        return {
            "obs_dim": self.obs_dim,
            "act_dim": self.act_dim,
            "params": self.params.to_dict(),
            "seed": self.seed,
            "normalisation": None if self.normalisation is None else self.normalisation.to_dict(),
            "alpha_bounds": None if self.alpha_bounds is None else self.alpha_bounds.to_dict(),
            "n_updates": self.n_updates,
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "critic_target": self.critic_target.state_dict(),
            "log_beta": self.log_beta.detach().clone(),
            "actor_optimizer": self.actor_optimizer.state_dict(),
            "q_optimizer": self.q_optimizer.state_dict(),
            "beta_optimizer": self.beta_optimizer.state_dict(),
            "update_generator": self.update_generator.get_state(),
            "act_generator": self.act_generator.get_state(),
        }

    @classmethod
    def from_checkpoint(cls, ckpt: dict[str, Any]) -> SACAgent:
        """Rebuild an agent from `checkpoint()` output."""
        norm, bounds = ckpt["normalisation"], ckpt["alpha_bounds"]
        agent = cls(
            ckpt["obs_dim"],
            ckpt["act_dim"],
            SACParams.from_dict(ckpt["params"]),
            ckpt["seed"],
            normalisation=None if norm is None else StateNormalisation.from_dict(norm),
            alpha_bounds=None if bounds is None else AlphaBounds.from_dict(bounds),
        )
        agent.actor.load_state_dict(ckpt["actor"])
        with torch.no_grad():
            agent.log_beta.copy_(ckpt["log_beta"])
        agent.act_generator.set_state(ckpt["act_generator"])
        agent.n_updates = int(ckpt["n_updates"])
        if not has_critics(ckpt):  # acting only (a superseded version): actor, temperature and acting RNG
            agent.trainable = False
            return agent
        if "critic" not in ckpt:
            ckpt = twin_from_separate_critics(ckpt)
        agent.critic.load_state_dict(ckpt["critic"])
        agent.critic_target.load_state_dict(ckpt["critic_target"])
        for name in ("actor_optimizer", "q_optimizer", "beta_optimizer"):
            load_optimizer(getattr(agent, name), ckpt[name])
        agent.update_generator.set_state(ckpt["update_generator"])
        return agent

    @staticmethod
    def acting_blob(blob: bytes) -> bytes | None:
        """The acting-only checkpoint (ACTING_KEYS) of a stored full one, None when `blob` is acting-only already:
        what evaluating or exporting a version needs, a tenth of a trained full one (0.28 of 3.07 MB: Adam keeps
        two moments per weight); training cannot resume from it. Works on the bytes: no networks are built."""
        ckpt = serialize.checkpoint_from_bytes(blob)
        if not has_critics(ckpt):
            return None
        return serialize.checkpoint_to_bytes({k: ckpt[k] for k in ACTING_KEYS})

    def state_dict_bytes(self) -> bytes:
        """The checkpoint as bytes (for the store's policy table)."""
        return serialize.checkpoint_to_bytes(self.checkpoint())

    @classmethod
    def from_bytes(cls, blob: bytes) -> SACAgent:
        """Inverse of `state_dict_bytes`."""
        return cls.from_checkpoint(serialize.checkpoint_from_bytes(blob))


def has_critics(ckpt: dict[str, Any]) -> bool:
    """True for a full (trainable) checkpoint, in either critic layout."""
    return "critic" in ckpt or "qf1" in ckpt


def twin_from_separate_critics(ckpt: dict[str, Any]) -> dict[str, Any]:
    """A checkpoint of the two-module layout (before issue 13: `qf1`, `qf2`, `qf1_target`, `qf2_target`, each a
    Linear-ReLU critic, and a q_optimizer over qf1's then qf2's parameters) in TwinQNetwork's layout. The
    weights, targets and Adam's moments and step counts are carried over exactly, so training resumes where it
    stopped."""
    n_layers = len(ckpt["params"]["hidden_sizes"]) + 1
    keys, names = single_critic_keys(n_layers), twin_keys(n_layers)

    def twin(first: str, second: str) -> dict[str, torch.Tensor]:
        stacked = stack_critic_tensors([[ckpt[first][key] for key in keys], [ckpt[second][key] for key in keys]])
        return dict(zip(names, stacked, strict=True))

    old = ckpt["q_optimizer"]
    n = len(keys)
    (group,) = old["param_groups"]
    if list(group["params"]) != list(range(2 * n)):
        raise PolicyBlobError("unexpected critic optimiser layout in a two-critic checkpoint")
    state: dict[int, dict[str, torch.Tensor]] = {}
    if old["state"]:
        moments = {m: stack_critic_tensors([[old["state"][i][m] for i in range(n)],
                                            [old["state"][n + i][m] for i in range(n)]])
                   for m in ("exp_avg", "exp_avg_sq")}
        state = {k: {"step": old["state"][k]["step"].clone(), "exp_avg": moments["exp_avg"][k],
                     "exp_avg_sq": moments["exp_avg_sq"][k]} for k in range(n)}
    q_optimizer = {"state": state, "param_groups": [{**group, "params": list(range(n))}]}
    return {**ckpt, "critic": twin("qf1", "qf2"), "critic_target": twin("qf1_target", "qf2_target"),
            "q_optimizer": q_optimizer}
