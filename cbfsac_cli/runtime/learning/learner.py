"""SAC training rounds on the store's replay buffer, and policy versions in and out of the store."""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch
from sqlalchemy.engine import Engine

from cbfsac_cli.config import Config
from cbfsac_cli.errors import UsageError
from cbfsac_cli.rl.alpha_update import action_from_alpha_dot, unscale_action
from cbfsac_cli.rl.sac import Batch, SACAgent
from cbfsac_cli.rl.state import STATE_DIM
from cbfsac_cli.runtime import params
from cbfsac_cli.runtime.policy import load_agent  # noqa: F401 - where bench/ and tests load a stored agent from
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


#: (store URL, policy version) -> the (alpha_dot_min, alpha_dot_max) the version acts with, None when it has none
#: recorded or its weights were pruned. A version's bounds never change.
_POLICY_RATES: dict[tuple[str, int], tuple[float, float] | None] = {}


def _policy_rates(engine: Engine, version: int) -> tuple[float, float] | None:
    key = (engine.url.render_as_string(hide_password=True), int(version))
    if key not in _POLICY_RATES:
        from cbfsac_cli.rl.serialize import checkpoint_from_bytes

        try:
            bounds = checkpoint_from_bytes(policies.load_policy(engine, int(version))[1]).get("alpha_bounds")
        except (UsageError, ValueError):  # pruned or unreadable: the run's config answers instead
            bounds = None
        _POLICY_RATES[key] = None if not bounds else (float(bounds["alpha_dot_min"]), float(bounds["alpha_dot_max"]))
    return _POLICY_RATES[key]


def collection_rates(engine: Engine, window: RecentWindow, cfg: Config, controller: str
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Per tuple, the (alpha_dot_min, alpha_dot_max) its alpha_dot was scaled with when it was collected: the
    acting policy's recorded alpha bounds, for random actions the collecting run's stored config, `cfg` only
    where neither says. Unscaling with today's config instead made a `--set zcbf.*.alpha_dot_max` between
    collect and train change what the learner trained on."""
    from cbfsac_cli.store.episodes import collection_sources

    now = params.alpha_bounds(cfg, controller)
    episodes, where = np.unique(window.episode_id, return_inverse=True)
    sources, configs = collection_sources(engine, episodes.tolist())
    table = np.empty((episodes.size, 2))
    for k, episode in enumerate(episodes.tolist()):
        version, run = sources.get(episode, (None, -1))
        rates = _policy_rates(engine, version) if version is not None else None
        rates = rates or params.stored_alpha_rates(configs.get(run, {}), controller)
        table[k] = rates or (now.alpha_dot_min, now.alpha_dot_max)
    return table[where, 0], table[where, 1]


def window_batch(window: RecentWindow, cfg: Config, controller: str,
                 rates: tuple[np.ndarray, np.ndarray] | None = None) -> Batch:
    """The whole window as float32 tensors in the agent's batch layout, with the stored unit action, or for
    tuples stored without one the logged alpha_dot turned back into it with `rates` (per tuple,
    `collection_rates`; default today's bounds for every tuple):
    converted once per round, so an update only gathers its rows (no per-update float64 copies and
    conversions)."""
    if rates is None:
        action = action_from_alpha_dot(window.a, params.alpha_bounds(cfg, controller))
    else:
        action = unscale_action(window.a, *rates)
    if window.action.size:  # the stored unit action where there is one (rows since revision 0003)
        action = np.where(np.isnan(window.action), action, window.action)
    action = np.clip(action, -1.0, 1.0)

    def t(x: np.ndarray) -> torch.Tensor:
        return torch.as_tensor(np.ascontiguousarray(x), dtype=torch.float32)

    return Batch(s=t(window.s), a=t(action[:, None]), r=t(window.r), s_next=t(window.s_next),
                 done=t(window.done.astype(np.float32)))


def train_round(engine: Engine, agent: SACAgent, cfg: Config, controller: str, updates: int,
                rng: np.random.Generator, on_update: Callable[[int], None] | None = None,
                stop: Callable[[], bool] | None = None) -> RoundResult:
    """`updates` SAC steps on mini-batches drawn uniformly from the newest N_d tuples of `controller`; fewer
    when `stop()` turns true between two of them (the result counts the steps taken)."""
    batch_size, capacity = params.replay_window(cfg)
    window = load_recent(engine, capacity, controller=controller, robot=None)
    n = window.ids.size
    if n < batch_size:
        return RoundResult(updates=0, window=n, metrics={})
    unscaled = window.action.size == 0 or bool(np.isnan(window.action).any())  # tuples stored before 0003
    whole = window_batch(window, cfg, controller,
                         collection_rates(engine, window, cfg, controller) if unscaled else None)
    sums: dict[str, float] = {}
    done = 0
    for k in range(updates):
        if stop is not None and stop():
            break
        rows = torch.from_numpy(rng.choice(n, size=batch_size, replace=False))
        losses = agent.update(Batch(*(part.index_select(0, rows) for part in whole)))
        for key, value in losses.items():
            sums[key] = sums.get(key, 0.0) + value
        done = k + 1
        if on_update is not None:
            on_update(done)
    return RoundResult(updates=done, window=n, metrics={k: v / max(done, 1) for k, v in sums.items()})


def describe(meta: policies.PolicyMeta) -> str:
    return json.dumps({"version": meta.version, "controller": meta.controller, "parent": meta.parent_version,
                       "transitions_seen": meta.transitions_seen})
