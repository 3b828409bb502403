"""`cbfsac collect`: SAC episodes into the replay buffer, with the paper's synchronous training loop.

Synchronous mode (updates_per_episode K > 0, paper V-C): after each terminal state, K SAC updates on
mini-batches from the newest N_d tuples, then a new policy version. With several workers the episodes of one
wave run in parallel with the same policy; the K updates per finished episode follow the wave. K = 0 only
collects (for `cbfsac train --watch`, the asynchronous mode).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import nullcontext
from dataclasses import dataclass, field

import numpy as np
from sqlalchemy.engine import Engine

from cbfsac_cli.config import Config
from cbfsac_cli.errors import UsageError
from cbfsac_cli.geometry.world import World
from cbfsac_cli.rl.sac import SACAgent
from cbfsac_cli.runtime import learner
from cbfsac_cli.runtime.executor import EpisodeExecutor, LocalExecutor
from cbfsac_cli.runtime.pool import Job, WorkerSetup, episode_seed
from cbfsac_cli.store import policies
from cbfsac_cli.store.replay import count_transitions


@dataclass(frozen=True)
class CollectPlan:
    """controller: mpc | pd; policy: "latest", "random" or a version number; updates: K per episode."""

    controller: str
    worlds: Sequence[World]
    episodes_per_world: int
    policy: str
    updates: int
    workers: int
    seed: int
    robot: str = "jackal"


@dataclass
class CollectState:
    """What the loop holds between episodes: the agent being trained and its newest version."""

    agent: SACAgent | None
    version: int | None
    blob: bytes | None = None
    episodes: int = 0
    transitions: int = 0
    outcomes: dict[str, int] = field(default_factory=dict)


def _start(engine: Engine, cfg: Config, plan: CollectPlan, run_id: int) -> CollectState:
    """The agent to collect with: the named/latest stored policy, a fresh one, or none (random actions)."""
    if plan.policy == "random":
        agent = learner.new_agent(cfg, plan.controller, plan.seed) if plan.updates > 0 else None
        return CollectState(agent=agent, version=None)
    mine = any(m.controller == plan.controller for m in policies.list_policies(engine))
    if plan.policy == "latest" and not mine:
        if plan.updates == 0:
            return CollectState(agent=None, version=None)  # nothing to act with yet: random actions
        agent = learner.new_agent(cfg, plan.controller, plan.seed)
        version = learner.save_agent(engine, agent, None, 0, plan.controller, {"note": "initial weights"}, run_id)
        return CollectState(agent=agent, version=version, blob=agent.state_dict_bytes())
    wanted = None if plan.policy == "latest" else plan.policy
    version, agent, meta = learner.load_agent(engine, wanted or "latest",
                                              controller=plan.controller if wanted is None else None,
                                              for_training=plan.updates > 0)
    if learner.policy_controller(meta) != plan.controller:
        raise UsageError(f"policy {version} was trained for {meta.controller}, not {plan.controller}")
    return CollectState(agent=agent, version=version, blob=agent.state_dict_bytes())


def _jobs(plan: CollectPlan, state: CollectState, wave: Sequence[tuple[World, int]]) -> list[Job]:
    return [Job(world=w, controller=plan.controller, cbf="sac", trial=e, seed=episode_seed(plan.seed, w, e),
                robot=plan.robot, policy_version=state.version, explore=True,
                policy_blob=state.blob if state.version is not None else None) for w, e in wave]


def _follow_latest(engine: Engine, plan: CollectPlan, state: CollectState) -> int | None:
    """A collector that does not train (--updates-per-episode 0) asked for --policy latest acts with the newest
    version for its controller, checked as each episode starts: the one a `train --watch` beside it published
    last. Returns the version when it switched (it never did before: every episode acted with the start's)."""
    if plan.policy != "latest" or plan.updates > 0:
        return None
    meta = policies.latest_policy(engine, controller=plan.controller)
    if meta is None or meta.version == state.version:
        return None
    state.version, state.blob, _ = policies.load_readable_policy(engine, meta.version)
    return state.version


def _batches(engine: Engine, plan: CollectPlan, state: CollectState, order: Sequence[tuple[World, int]],
             on_policy: Callable[[int], None] | None) -> Iterator[Iterable[Job]]:
    """The jobs in the groups the pool runs them: with training (K > 0), waves of one episode per worker, all
    acting with the policy the last round published; without, one stream whose jobs are made as workers free
    up, each with the newest version (a wave waited for its longest episode: --workers 2 was no faster)."""
    if plan.updates > 0:
        size = max(1, plan.workers)
        for start in range(0, len(order), size):
            yield _jobs(plan, state, order[start:start + size])
        return

    def stream() -> Iterator[Job]:
        for item in order:
            switched = _follow_latest(engine, plan, state)
            if switched is not None and on_policy is not None:
                on_policy(switched)
            yield from _jobs(plan, state, [item])

    yield stream()


def collect(engine: Engine, cfg: Config, setup: WorkerSetup, plan: CollectPlan, run_id: int,
            on_episode: Callable[[Job, dict[str, object]], None] | None = None,
            on_round: Callable[[int, learner.RoundResult], None] | None = None,
            on_policy: Callable[[int], None] | None = None,
            executor: EpisodeExecutor | None = None) -> CollectState:
    """Run the plan's episodes (world order, episodes_per_world each), training after each wave as configured.
    on_policy(version): a collector following `latest` switched to a newer version. executor: where the
    episodes run (the command's; it stays open), default local worker processes (plan.workers)."""
    state = _start(engine, cfg, plan, run_id)
    rng = np.random.default_rng(plan.seed)
    order = [(w, e) for w in plan.worlds for e in range(plan.episodes_per_world)]  # the paper: 5 per world
    # One executor for the command, not one per wave.
    with nullcontext(executor) if executor is not None else LocalExecutor(setup, plan.workers, engine) as pool:
        for batch in _batches(engine, plan, state, order, on_policy):
            finished = 0
            # In job order, whichever worker finishes first, recorded here: the store's order (and so the
            # replay window the updates sample) is the same with any number of workers, on any executor.
            for job, result in pool.run(batch, ordered=True, record_into=run_id):
                meta = dict(result.meta)
                state.episodes += 1
                state.transitions += 0 if result.transitions is None else len(result.transitions["r"])
                state.outcomes[str(meta["outcome"])] = state.outcomes.get(str(meta["outcome"]), 0) + 1
                finished += 1
                if on_episode is not None:
                    on_episode(job, meta)
            if plan.updates > 0 and state.agent is not None:
                _train_after_wave(engine, cfg, plan, state, rng, finished, run_id, on_round)
    return state


def _train_after_wave(engine: Engine, cfg: Config, plan: CollectPlan, state: CollectState,
                      rng: np.random.Generator, finished: int, run_id: int,
                      on_round: Callable[[int, learner.RoundResult], None] | None) -> None:
    assert state.agent is not None
    result = learner.train_round(engine, state.agent, cfg, plan.controller, plan.updates * finished, rng)
    if result.updates == 0:
        return  # fewer tuples than one batch so far: keep collecting
    seen = count_transitions(engine, controller=plan.controller)
    state.version = learner.save_agent(engine, state.agent, state.version, seen, plan.controller,
                                       {**result.metrics, "updates": result.updates, "window": result.window},
                                       run_id)
    state.blob = state.agent.state_dict_bytes()
    if on_round is not None:
        on_round(state.version, result)
