"""`cbfsac train`: SAC rounds from whatever the store holds, once or asynchronously (`--watch`).

The asynchronous mode (paper V-C, for long or real-world runs) polls the store and runs a round each time
N_r new tuples have landed, publishing a new policy version that collectors with `--policy latest` pick up
at their next episode.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from sqlalchemy.engine import Engine

from cbfsac_cli.config import Config
from cbfsac_cli.errors import UsageError
from cbfsac_cli.runtime import params
from cbfsac_cli.runtime.learning import learner
from cbfsac_cli.runtime.policy import load_agent
from cbfsac_cli.store.replay import count_transitions, max_transition_id, transitions_since


@dataclass(frozen=True)
class Published:
    """A policy version a round produced."""

    version: int
    parent: int | None
    result: learner.RoundResult


def _agent(engine: Engine, cfg: Config, controller: str, policy: str, seed: int | None):  # noqa: ANN202
    if policy == "new":
        return None, learner.new_agent(cfg, controller, seed)
    version, agent, _ = load_agent(engine, policy, controller, for_training=True)
    return version, agent


def train_once(engine: Engine, cfg: Config, controller: str, updates: int, policy: str, seed: int | None,
               run_id: int, on_update: Callable[[int], None] | None = None) -> Published:
    """One round of `updates` SAC steps from the newest N_d tuples of `controller`; saves a new version."""
    parent, agent = _agent(engine, cfg, controller, policy, seed)
    rng = np.random.default_rng(seed)
    result = learner.train_round(engine, agent, cfg, controller, updates, rng, on_update)
    if result.updates == 0:
        batch = params.replay_window(cfg)[0]
        raise UsageError(f"the store holds {result.window} {controller} transitions, fewer than a batch of "
                         f"{batch}: collect more first (cbfsac collect --controller {controller})")
    version = learner.save_agent(engine, agent, parent, count_transitions(engine, controller=controller), controller,
                                 {**result.metrics, "updates": result.updates, "window": result.window}, run_id)
    return Published(version=version, parent=parent, result=result)


def watch(engine: Engine, cfg: Config, controller: str, every: int, updates: int, policy: str, seed: int | None,
          run_id: int, poll_s: float, on_round: Callable[[Published], None],
          on_poll: Callable[[int], None] | None = None, max_rounds: int | None = None) -> int:
    """Run a round each time `every` (N_r) new tuples have landed; returns the rounds run. Stops on Ctrl-C
    (KeyboardInterrupt propagates to the caller, between rounds or mid-round; a round is published whole or
    not at all), or after max_rounds."""
    parent, agent = _agent(engine, cfg, controller, policy, seed)
    rng = np.random.default_rng(seed)
    seen_id = max_transition_id(engine)  # N_r counts tuples that land after the watcher starts
    rounds = 0
    while max_rounds is None or rounds < max_rounds:
        fresh = transitions_since(engine, seen_id)
        if on_poll is not None:
            on_poll(fresh)
        if fresh < every:
            time.sleep(poll_s)
            continue
        seen_id = max_transition_id(engine)
        result = learner.train_round(engine, agent, cfg, controller, updates, rng)
        if result.updates == 0:
            continue  # not a batch of this controller's tuples yet
        seen = count_transitions(engine, controller=controller)
        version = learner.save_agent(engine, agent, parent, seen, controller,
                                     {**result.metrics, "updates": result.updates, "window": result.window}, run_id)
        on_round(Published(version=version, parent=parent, result=result))
        parent = version
        rounds += 1
    return rounds
