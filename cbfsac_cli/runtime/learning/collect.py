"""`cbfsac collect`: SAC episodes into the replay buffer, with the paper's training loop, asynchronous or synchronous.

Asynchronous protocol (plan.protocol "async", updates_per_episode K > 0): a learner process
(runtime.learning.async_learner) runs beside the collectors and owes K SAC updates per recorded episode,
publishing a version per round of at most K; each episode acts with the newest version published when it
starts, and starts only once the learner owes for at most plan.max_lag recorded episodes (1: episode e+1 runs
while the learner pays for episode e, so the two overlap and the policy keeps the paper's ratio as it collects;
the learner is never waited for while the store holds less than a batch); when collection ends the learner
pays what is still owed, so the final version has had exactly episodes x K updates. Which version each
episode acted with is recorded (episodes.policy_version); which tuples each update drew, and so the weights, depend
on timing.

Synchronous protocol ("sync", paper V-C as written): after each terminal state, K SAC updates on mini-batches
from the newest N_d tuples, then a new policy version. With several workers the episodes of one wave run in
parallel with the same policy; the K updates per finished episode follow the wave. Reproducible.

K = 0 only collects (for `cbfsac train --watch` beside it).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import nullcontext
from dataclasses import dataclass, field

import numpy as np
from sqlalchemy.engine import Engine

from cbfsac_cli.config import Config
from cbfsac_cli.geometry.world import World
from cbfsac_cli.modes import CbfMode
from cbfsac_cli.rl.sac import SACAgent
from cbfsac_cli.runtime.execution.executor import EpisodeExecutor, LocalExecutor
from cbfsac_cli.runtime.execution.pool import Job, WorkerSetup, episode_seed
from cbfsac_cli.runtime.learning import learner
from cbfsac_cli.runtime.policy import LATEST, has_policy, load_agent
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
    protocol: str = "sync"
    threads: int = 1  # torch threads of the asynchronous learner process
    # Asynchronous: recorded episodes the learner may owe updates for when the next episode starts (0: each
    # episode acts with the version paid for every episode before it; None: collection never waits).
    max_lag: int | None = 1


#: The values of `cbfsac collect --protocol`.
PROTOCOLS: tuple[str, ...] = ("async", "sync")


@dataclass
class CollectState:
    """What the loop holds between episodes: the agent being trained and its newest version."""

    agent: SACAgent | None
    version: int | None
    blob: bytes | None = None
    episodes: int = 0
    transitions: int = 0
    outcomes: dict[str, int] = field(default_factory=dict)
    updates: int = 0  # SAC updates this command ran (asynchronous protocol)
    unpaid: int = 0  # updates owed that could not run: fewer tuples than a batch at the end (asynchronous)


def _start(engine: Engine, cfg: Config, plan: CollectPlan, run_id: int) -> CollectState:
    """The agent to collect with: the named/latest stored policy, a fresh one, or none (random actions)."""
    if plan.policy == "random":
        agent = learner.new_agent(cfg, plan.controller, plan.seed) if plan.updates > 0 else None
        return CollectState(agent=agent, version=None)
    if plan.policy == LATEST and not has_policy(engine, plan.controller):
        if plan.updates == 0:
            return CollectState(agent=None, version=None)  # nothing to act with yet: random actions
        agent = learner.new_agent(cfg, plan.controller, plan.seed)
        version = learner.save_agent(engine, agent, None, 0, plan.controller, {"note": "initial weights"}, run_id)
        return CollectState(agent=agent, version=version, blob=agent.state_dict_bytes())
    version, agent, _ = load_agent(engine, plan.policy, plan.controller, for_training=plan.updates > 0)
    return CollectState(agent=agent, version=version, blob=agent.state_dict_bytes())


def _jobs(plan: CollectPlan, state: CollectState, wave: Sequence[tuple[World, int]]) -> list[Job]:
    return [Job(world=w, controller=plan.controller, cbf=CbfMode.sac.value, trial=e, seed=episode_seed(plan.seed, w, e),
                robot=plan.robot, policy_version=state.version, explore=True,
                policy_blob=state.blob if state.version is not None else None) for w, e in wave]


def _follow_latest(engine: Engine, plan: CollectPlan, state: CollectState) -> int | None:
    """A collector that does not train (--updates-per-episode 0) asked for --policy latest acts with the newest
    version for its controller, checked as each episode starts: the one a `train --watch` beside it published
    last. Returns the version when it switched (it never did before: every episode acted with the start's)."""
    if plan.policy != LATEST or plan.updates > 0:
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
            executor: EpisodeExecutor | None = None,
            on_learner: Callable[[dict[str, object]], None] | None = None) -> CollectState:
    """Run the plan's episodes (world order, episodes_per_world each), training after each wave as configured.
    on_policy(version): a collector following `latest` switched to a newer version. executor: where the
    episodes run (the command's; it stays open), default local worker processes (plan.workers).
    The asynchronous protocol (K > 0): see `collect_async` (on_learner; on_round is not called)."""
    if plan.protocol == "async" and plan.updates > 0:
        return collect_async(engine, cfg, setup, plan, run_id, on_episode, on_learner, on_policy, executor)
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


def _record_episode(state: CollectState, meta: dict[str, object], transitions: object) -> None:
    state.episodes += 1
    state.transitions += 0 if transitions is None else len(transitions["r"])  # type: ignore[index]
    state.outcomes[str(meta["outcome"])] = state.outcomes.get(str(meta["outcome"]), 0) + 1


def collect_async(engine: Engine, cfg: Config, setup: WorkerSetup, plan: CollectPlan, run_id: int,
                  on_episode: Callable[[Job, dict[str, object]], None] | None = None,
                  on_learner: Callable[[dict[str, object]], None] | None = None,
                  on_policy: Callable[[int], None] | None = None,
                  executor: EpisodeExecutor | None = None) -> CollectState:
    """The asynchronous protocol: episodes here (or on the executor's workers), the K updates per recorded
    episode in a learner process (runtime.learning.async_learner), versions picked up as each episode starts. Returns
    once the learner has paid every update owed. on_learner(message): each report of the learner (on another
    thread). on_policy(version): the episodes switched to a newer version. Ctrl-C (KeyboardInterrupt) or any
    failure: the learner publishes the updates since its last version and exits before this re-raises."""
    from cbfsac_cli.runtime.learning.async_learner import LearnerJob, LearnerProcess

    state = _start(engine, cfg, plan, run_id)
    assert state.agent is not None
    job = LearnerJob(store_url=engine.url.render_as_string(hide_password=False), cfg=cfg,
                     controller=plan.controller, run_id=run_id, updates_per_episode=plan.updates, seed=plan.seed,
                     threads=plan.threads, agent_blob=state.agent.state_dict_bytes(), parent_version=state.version)
    state.agent = None  # the learner process trains it
    order = [(w, e) for w in plan.worlds for e in range(plan.episodes_per_world)]
    learner_process = LearnerProcess(job, on_learner)

    def lag_kept() -> bool:
        """The learner owes for at most plan.max_lag recorded episodes (or cannot train yet): the paper's ratio
        while collecting, not only at the end. Raises LearnerError once the learner failed."""
        learner_process.check()
        if plan.max_lag is None:
            return True
        return learner_process.starved or learner_process.updates >= plan.updates * (state.episodes - plan.max_lag)

    def stream() -> Iterator[Job]:
        for item in order:
            newest = learner_process.newest
            if newest is not None and newest != state.version:
                state.version, state.blob, _ = policies.load_readable_policy(engine, newest)
                if on_policy is not None:
                    on_policy(newest)
            for job in _jobs(plan, state, [item]):
                yield dataclasses.replace(job, issued_at=time.time())

    with nullcontext(executor) if executor is not None else LocalExecutor(setup, plan.workers, engine) as pool:
        learner_process.start()
        try:
            # As episodes finish, whichever worker ran them: the learner's debt grows with each one recorded. With
            # a lag bound the next episode is issued only once every finished one is recorded and paid for down to
            # the lag (it was issued while a finished one waited unrecorded, with too old a version).
            for episode_job, result in pool.run(stream(), ordered=False, record_into=run_id,
                                                ready=lag_kept if plan.max_lag is not None else None):
                _record_episode(state, dict(result.meta), result.transitions)
                learner_process.episode_finished()
                if on_episode is not None:
                    on_episode(episode_job, dict(result.meta))
            learner_process.finish()
        except BaseException:
            learner_process.stop()
            raise
    state.version, state.updates = learner_process.newest, learner_process.updates
    state.unpaid = 0 if learner_process.short is None else int(learner_process.short["owed"])
    return state
