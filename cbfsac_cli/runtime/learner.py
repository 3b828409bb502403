"""SAC training rounds on the store's replay buffer, and policy versions in and out of the store."""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from sqlalchemy.engine import Engine

from cbfsac_cli.config import Config
from cbfsac_cli.errors import UsageError
from cbfsac_cli.rl.alpha_update import action_from_alpha_dot
from cbfsac_cli.rl.sac import Batch, SACAgent
from cbfsac_cli.rl.state import STATE_DIM
from cbfsac_cli.runtime import params
from cbfsac_cli.store import policies
from cbfsac_cli.store.replay import RecentWindow, load_recent


def limit_threads(threads: int) -> None:
    """Torch intra-op threads for training in this process. One is fastest here: the 2x256 networks are too small
    to split, and a second thread competing with the simulator or another worker made updates ~5x slower."""
    import torch

    torch.set_num_threads(max(1, int(threads)))


def new_agent(cfg: Config, controller: str, seed: int | None) -> SACAgent:
    """A fresh SAC agent for `controller`'s alpha bounds; the normalisation travels with its weights."""
    return SACAgent(STATE_DIM, 1, params.sac_params(cfg), seed=seed,
                    normalisation=params.state_normalisation(cfg, controller),
                    alpha_bounds=params.alpha_bounds(cfg, controller))


def load_agent(engine: Engine, version: int | str, controller: str | None = None, for_training: bool = False
               ) -> tuple[int, SACAgent, policies.PolicyMeta]:
    """(version, agent, meta) of `latest` (for `controller` when given) or a version number from the store;
    for_training: refuse a superseded version, which keeps only what acting needs."""
    if isinstance(version, str) and version != "latest":
        try:
            version = int(version)
        except ValueError:
            raise UsageError(f"policy must be 'latest', 'random' or a version number, not {version!r}") from None
    number, blob, meta = policies.load_readable_policy(engine, version, controller=controller)  # type: ignore[arg-type]
    agent = SACAgent.from_bytes(blob)
    if for_training and not agent.trainable:
        raise UsageError(f"policy version {number} was superseded and keeps only its actor (full training state "
                         f"stays with the newest version of a lineage): continue from `latest` or a newer version")
    return number, agent, meta


def save_agent(engine: Engine, agent: SACAgent, parent: int | None, transitions_seen: int, controller: str,
               metrics: dict[str, object], run_id: int | None) -> int:
    """Store the agent's full checkpoint (networks, targets, optimisers, temperature) as a new version; the
    parent, now superseded, keeps only what acting needs (a trained checkpoint is ~3.1 MB, its acting part 0.28 MB:
    training resumes from the newest version of a lineage, evaluation and export need only the actor)."""
    version = policies.save_policy(engine, agent.state_dict_bytes(), parent, transitions_seen, controller,
                                   metrics, run_id=run_id)
    if parent is not None:
        slim = SACAgent.acting_blob(policies.load_policy(engine, parent)[1])
        if slim is not None:  # not slimmed by an earlier child
            policies.replace_weights(engine, parent, slim)
    return version


@dataclass(frozen=True)
class RoundResult:
    """What one training round did: updates run, tuples in the window, mean losses."""

    updates: int
    window: int
    metrics: dict[str, float]


def to_batch(window: RecentWindow, idx: np.ndarray, cfg: Config, controller: str) -> Batch:
    """Mini-batch rows `idx` of the window, with the logged alpha_dot turned back into the unit action."""
    bounds = params.alpha_bounds(cfg, controller)
    action = np.clip(action_from_alpha_dot(window.a[idx], bounds), -1.0, 1.0)
    return Batch(s=window.s[idx], a=action[:, None], r=window.r[idx], s_next=window.s_next[idx],
                 done=window.done[idx].astype(np.float64))


def train_round(engine: Engine, agent: SACAgent, cfg: Config, controller: str, updates: int,
                rng: np.random.Generator, on_update: Callable[[int], None] | None = None) -> RoundResult:
    """`updates` SAC steps on mini-batches drawn uniformly from the newest N_d tuples of `controller`."""
    batch_size, capacity = cfg.sac.batch_size, cfg.sac.replay_capacity
    window = load_recent(engine, capacity, controller=controller, robot=None)
    n = window.ids.size
    if n < batch_size:
        return RoundResult(updates=0, window=n, metrics={})
    sums: dict[str, float] = {}
    for k in range(updates):
        idx = rng.choice(n, size=batch_size, replace=False)
        losses = agent.update(to_batch(window, idx, cfg, controller))
        for key, value in losses.items():
            sums[key] = sums.get(key, 0.0) + value
        if on_update is not None:
            on_update(k + 1)
    return RoundResult(updates=updates, window=n, metrics={k: v / max(updates, 1) for k, v in sums.items()})


def policy_controller(meta: policies.PolicyMeta) -> str:
    """The controller a stored policy was trained for (its alpha bounds depend on it)."""
    return meta.controller or "mpc"


def describe(meta: policies.PolicyMeta) -> str:
    return json.dumps({"version": meta.version, "controller": meta.controller, "parent": meta.parent_version,
                       "transitions_seen": meta.transitions_seen})
