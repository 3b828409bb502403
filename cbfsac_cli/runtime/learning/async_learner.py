"""The learner of `cbfsac collect --protocol async`: SAC updates in a process of its own beside the collectors.

Paper V-C's ratio, K = sac.updates_per_episode updates per finished episode, is kept as a debt: each episode the
collectors record adds K owed updates; the learner pays them in rounds of at most K (one episode's worth, so a
new version follows each episode while it keeps up), reloading the replay window each round, and publishes a
policy version after every round. Collectors act with the newest version as their next episode starts. When
collection ends the learner pays what is still owed, so the final version has had exactly episodes x K updates
more than the one it started from.

The process shares only the store (its own engine) and four primitives with the command: a counter of recorded
episodes, `over` (collection ended: pay the debt and exit), `stop` (Ctrl-C: publish the updates since the last
version and exit) and a queue of messages back. It ignores Ctrl-C itself: the command decides.
"""

from __future__ import annotations

import queue
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from sqlalchemy.engine import Engine

from cbfsac_cli.config import Config
from cbfsac_cli.errors import CbfsacError

#: [s] how often an idle learner looks for newly finished episodes.
POLL_S = 0.05
#: [s] how long the command waits for the learner to publish and exit after Ctrl-C.
STOP_WAIT_S = 30.0


class LearnerError(CbfsacError):
    """The learner process failed (its reason in the message); finished episodes and versions are kept. Exit code
    3 where the store failed it (a full disk, the server gone), as for every other store error; else 1."""


def _error_message(exc: BaseException, store_url: str) -> dict[str, Any]:
    """The learner's last message: why it failed, and the exit code the command should end with."""
    from cbfsac_cli.store.engine import store_error
    from cbfsac_cli.store.runs import failure_reason

    error = store_error(exc, store_url) if isinstance(exc, Exception) else None
    if error is not None:
        return {"kind": "error", "reason": str(error), "exit_code": error.exit_code}
    return {"kind": "error", "reason": failure_reason(exc), "exit_code": LearnerError.exit_code}


@dataclass(frozen=True)
class LearnerJob:
    """What the learner process needs: the store, the run's config, whose transitions, K, the seed of the
    mini-batch draws, torch threads, and the agent to continue (its bytes and stored version, None if unsaved)."""

    store_url: str
    cfg: Config
    controller: str
    run_id: int
    updates_per_episode: int
    seed: int
    threads: int
    agent_blob: bytes
    parent_version: int | None


def learn(engine: Engine, job: LearnerJob, finished: Callable[[], int], over: Callable[[], bool],
          stop: Callable[[], bool], report: Callable[[dict[str, Any]], None], poll_s: float = POLL_S) -> int:
    """The learner's loop (any process): rounds until `over()` and no debt, or `stop()`; the updates it ran.
    report(message): {"kind": "published", "version", "updates" (this run's so far), "round", "window",
    "n_updates" (the agent's lifetime count), "qf1_loss"}; {"kind": "starved", "window"} once when the store
    holds fewer tuples than a batch while updates are owed (the debt waits for more episodes, and collectors
    must not wait for it); {"kind": "short", "window", "owed"} when collection ended so (those updates
    cannot run)."""
    from cbfsac_cli.rl.sac import SACAgent
    from cbfsac_cli.runtime.learning import learner
    from cbfsac_cli.store.replay import count_transitions

    agent = SACAgent.from_bytes(job.agent_blob)
    rng = np.random.default_rng(job.seed)
    k, parent, done, starved = job.updates_per_episode, job.parent_version, 0, False
    while not stop():
        ended = over()  # read before the count: once it is set, the count is final
        owed = k * finished() - done
        if owed <= 0:
            if ended:
                break
            time.sleep(poll_s)
            continue
        result = learner.train_round(engine, agent, job.cfg, job.controller, min(owed, k), rng, stop=stop)
        if result.updates == 0:
            if stop():
                break
            if ended:  # the debt can never be paid: fewer tuples than one batch
                report({"kind": "short", "window": result.window, "owed": owed})
                break
            if not starved:
                report({"kind": "starved", "window": result.window})
                starved = True
            time.sleep(poll_s)  # not a batch of tuples yet: the debt waits for more episodes
            continue
        done += result.updates
        starved = False
        seen = count_transitions(engine, controller=job.controller)
        metrics = {**result.metrics, "updates": result.updates, "window": result.window, "protocol": "async",
                   "episodes_paid": done / k}
        parent = learner.save_agent(engine, agent, parent, seen, job.controller, metrics, job.run_id)
        report({"kind": "published", "version": parent, "updates": done, "round": result.updates,
                "window": result.window, "n_updates": agent.n_updates,
                "qf1_loss": result.metrics.get("qf1_loss", float("nan"))})
    return done


def _main(job: LearnerJob, finished: Any, over: Any, stop: Any, messages: Any, parent_pid: int) -> None:
    """The learner process: one torch thread, its own store engine; every failure becomes one message. Ctrl-C
    and SIGTERM, which reach the whole process group, are the command's to handle (it sets `stop`, and the
    learner publishes before it exits); the learner ends with the command in any case (die_with_parent)."""
    for number in (signal.SIGINT, signal.SIGTERM):
        signal.signal(number, signal.SIG_IGN)
    from cbfsac_cli.runtime.execution.pool import die_with_parent

    die_with_parent(parent_pid)
    try:
        from cbfsac_cli.runtime.learning.learner import limit_threads
        from cbfsac_cli.store import schema

        limit_threads(job.threads)
        engine = schema.open_store(job.store_url)
        learn(engine, job, lambda: int(finished.value), over.is_set, stop.is_set, messages.put)
    except BaseException as exc:  # noqa: BLE001 - reported to the command, which fails the run with it
        messages.put(_error_message(exc, job.store_url))
        raise SystemExit(1) from None
    messages.put({"kind": "exit"})


class LearnerProcess:
    """The command's handle on the learner process. on_message(message) runs on a thread of this process for
    each report (see `learn`); `newest` is the newest version published so far (None before the first)."""

    def __init__(self, job: LearnerJob, on_message: Callable[[dict[str, Any]], None] | None = None) -> None:
        import os

        from cbfsac_cli.runtime.execution.worker_start import prepare_workers, worker_context

        prepare_workers()  # the fork server (a no-op when started): the learner forks ready, torch imported
        ctx = worker_context()
        self._finished, self._over, self._stop = ctx.Value("q", 0), ctx.Event(), ctx.Event()
        self._messages = ctx.Queue()
        self._process = ctx.Process(target=_main, name="cbfsac-learner", daemon=True,
                                    args=(job, self._finished, self._over, self._stop, self._messages, os.getpid()))
        self._on_message = on_message
        self.newest: int | None = job.parent_version
        self.updates = 0
        self.error: str | None = None
        self.error_exit_code = LearnerError.exit_code
        self.short: dict[str, Any] | None = None
        self.starved = False  # the learner could not train: fewer tuples than a batch (until it publishes)
        self._exited = threading.Event()
        self._reader = threading.Thread(target=self._read, name="cbfsac-learner-reader", daemon=True)

    def start(self) -> None:
        self._process.start()
        self._reader.start()

    def _read(self) -> None:
        while True:
            try:
                message = self._messages.get(timeout=0.2)
            except queue.Empty:
                if not self._process.is_alive():
                    break  # died without a word (killed)
                continue
            kind = message.get("kind")
            if kind == "published":
                self.newest, self.updates = int(message["version"]), int(message["updates"])
                self.starved = False
            elif kind == "starved":
                self.starved = True
            elif kind == "short":
                self.short = message
            elif kind == "error":
                self.error = str(message["reason"])
                self.error_exit_code = int(message.get("exit_code", LearnerError.exit_code))
            if kind in ("exit", "error"):
                break
            if self._on_message is not None:
                self._on_message(message)
        self._exited.set()

    def episode_finished(self) -> None:
        """One more episode recorded in the store: K more updates owed."""
        with self._finished.get_lock():
            self._finished.value += 1
        self.check()

    def check(self) -> None:
        """Raise LearnerError when the learner has failed or died."""
        if self.error is not None:
            raise LearnerError(f"the learner process failed: {self.error}", exit_code=self.error_exit_code)
        if self._exited.is_set() and not self._over.is_set() and not self._stop.is_set():
            raise LearnerError(f"the learner process ended early (exit code {self._process.exitcode})")

    def finish(self) -> None:
        """Collection has ended: wait while the learner pays the updates still owed, then it exits."""
        self._over.set()
        while not self._exited.wait(0.2):
            pass
        self._process.join(STOP_WAIT_S)
        self.check()
        if self._process.exitcode not in (0, None):
            raise LearnerError(f"the learner process ended with exit code {self._process.exitcode}")

    def stop(self) -> None:
        """Ctrl-C or a failure: the learner publishes the updates since its last version and exits."""
        self._stop.set()
        self._process.join(STOP_WAIT_S)
        if self._process.is_alive():
            self._process.kill()  # it ignores SIGTERM
            self._process.join(5.0)
        self._exited.wait(1.0)
