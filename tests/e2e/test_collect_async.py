"""`cbfsac collect --protocol async` (the default): a learner process beside the collectors keeps the paper's
K updates per finished episode, publishes versions the next episodes act with, pays what it owes when
collection ends, and on Ctrl-C publishes what it ran and leaves the store consistent."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from sqlalchemy import func, select
from typer.testing import CliRunner

from cbfsac_cli.cli.main import app
from cbfsac_cli.store import find_run, make_engine
from cbfsac_cli.store.models import Episode, Policy, Transition

runner = CliRunner()
FAST = ["--set", "sac.batch_size=32", "--set", "episode.timeout_s=15.0", "--set", "sac.hidden=[32, 32]"]
K = 20


def _versions(url: str) -> tuple[list[int | None], list[tuple[int, int | None, dict]]]:
    """(policy_version of each episode in store order, (version, parent, metrics) of each policy)."""
    with make_engine(url).connect() as conn:
        acted = [v for (v,) in conn.execute(select(Episode.policy_version).order_by(Episode.id))]
        published = [tuple(r) for r in conn.execute(select(Policy.version, Policy.parent_version, Policy.metrics)
                                                    .order_by(Policy.version))]
    return acted, published


def _n_updates(url: str, version: int | str = "latest") -> int:
    from cbfsac_cli.runtime.learning import learner

    return learner.load_agent(make_engine(url), version)[1].n_updates


@pytest.mark.timeout(300)
def test_async_collect_ends_with_exactly_episodes_times_k_updates(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'async.db'}"
    out = runner.invoke(app, ["--db", url, *FAST, "--set", f"sac.updates_per_episode={K}", "collect", "--controller",
                              "pd", "--worlds", "7,21", "--episodes-per-world", "2", "--policy", "random"])
    assert out.exit_code == 0, out.output
    assert "collected 4 episodes" in out.output and f"after {4 * K} updates" in " ".join(out.output.split())
    acted, published = _versions(url)
    assert len(acted) == 4 and published
    assert _n_updates(url) == 4 * K  # the final policy: exactly episodes x K updates
    assert sum(m["updates"] for _, _, m in published) == 4 * K
    assert all(m["updates"] <= K and m["protocol"] == "async" for _, _, m in published)  # a round per episode's worth
    assert [p for _, p, _ in published] == [None, *[v for v, _, _ in published[:-1]]]  # one lineage
    # Each episode acted with a version published before it started: never a newer one than a later episode's.
    numbered = [-1 if v is None else v for v in acted]
    assert numbered == sorted(numbered) and set(acted) <= {None, *(v for v, _, _ in published)}


@pytest.mark.timeout(300)
def test_with_max_lag_0_each_episode_acts_with_the_version_paid_for_all_before_it(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'lag0.db'}"
    out = runner.invoke(app, ["--db", url, *FAST, "--set", f"sac.updates_per_episode={K}", "collect", "--controller",
                              "pd", "--worlds", "7,21", "--episodes-per-world", "2", "--policy", "random",
                              "--max-lag", "0"])
    assert out.exit_code == 0, out.output
    acted, published = _versions(url)
    assert [v for v, _, _ in published] == [1, 2, 3, 4]
    assert acted == [None, 1, 2, 3]  # random first, then the version the learner published meanwhile
    assert _n_updates(url) == 4 * K


def test_the_collector_does_not_wait_for_a_learner_that_cannot_train_yet(tmp_path: Path) -> None:
    """Below one batch the debt cannot be paid: collection goes on (it waited forever), the learner pays once
    enough tuples are in, and the updates owed for the first episodes are not lost (sync skips them)."""
    url = f"sqlite:///{tmp_path / 'starved.db'}"
    out = runner.invoke(app, ["--db", url, *FAST, "--set", "sac.batch_size=120", "--set",
                              f"sac.updates_per_episode={K}", "collect", "--controller", "pd", "--worlds", "7,21",
                              "--episodes-per-world", "2", "--policy", "random", "--max-lag", "0"])
    assert out.exit_code == 0, out.output
    acted, published = _versions(url)
    assert acted[0] is None and acted[1] is None  # ~50 tuples an episode: two episodes before a batch
    assert _n_updates(url) == 4 * K


@pytest.mark.timeout(300)
def test_the_sync_protocol_is_unchanged_and_reproducible(tmp_path: Path) -> None:
    """--protocol sync: K updates after each episode, in the command's process; two runs store the same bytes."""
    stored = []
    for name in ("a", "b"):
        url = f"sqlite:///{tmp_path / f'{name}.db'}"
        out = runner.invoke(app, ["--db", url, *FAST, "--set", "episode.timeout_s=6.0", "collect", "--controller", "pd",
                                  "--worlds", "7,21", "--episodes-per-world", "1", "--updates-per-episode", "3",
                                  "--policy", "random", "--protocol", "sync"])
        assert out.exit_code == 0, out.output
        assert "policy v2: 3 updates" in out.output  # the synchronous loop's line per round
        with make_engine(url).connect() as conn:
            stored.append((conn.execute(select(Transition.alpha_dot, Transition.reward).order_by(Transition.id)).all(),
                           [b for (b,) in conn.execute(select(Policy.weights).order_by(Policy.version))]))
        assert _n_updates(url) == 2 * 3
        assert "protocol" not in _versions(url)[1][-1][2]
    assert stored[0] == stored[1]


@pytest.mark.timeout(300)
def test_ctrl_c_publishes_what_the_learner_ran_and_keeps_the_store_consistent(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'int.db'}"
    k = 3000  # ~5 s of updates per episode at batch 32: the learner is mid-debt when Ctrl-C comes
    proc = subprocess.Popen([sys.executable, "-m", "cbfsac_cli", "--db", url, *FAST, "--set",
                             f"sac.updates_per_episode={k}", "collect", "--controller", "pd", "--worlds", "7,14,21",
                             "--episodes-per-world", "1", "--policy", "random"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"},
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 180
    published = 0
    while published < 1 and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.2)
        try:
            with make_engine(url).connect() as conn:
                published = conn.execute(select(func.count()).select_from(Policy)).scalar_one()
        except Exception:  # noqa: BLE001 - the store is not created yet
            continue
    assert published >= 1 and proc.poll() is None, "no version was published while the command ran"
    os.killpg(proc.pid, signal.SIGINT)  # as a terminal's Ctrl-C does: the learner process gets it too
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    assert len([line for line in out.splitlines() if "interrupted" in line]) == 1, out
    engine = make_engine(url)
    run = find_run(engine, kind="collect")
    assert run is not None and run.status == "interrupted"
    with engine.connect() as conn:
        episodes = conn.execute(select(func.count()).select_from(Episode)).scalar_one()
        claimed = conn.execute(select(func.coalesce(func.sum(Episode.n_transitions), 0))).scalar_one()
        rows = conn.execute(select(func.count()).select_from(Transition)).scalar_one()
    assert rows == claimed  # whole episodes only
    _, versions = _versions(url)
    ran = sum(m["updates"] for _, _, m in versions)
    assert _n_updates(url) == ran  # the newest version holds every update the learner ran, the last partial
    assert k <= ran <= k * episodes
    for version, _, _ in versions:  # every version loads (superseded ones as actors)
        _n_updates(url, version)


@pytest.mark.timeout(300)
def test_a_changed_alpha_dot_range_between_collect_and_train_leaves_training_identical(tmp_path: Path) -> None:
    """The learner unscales each tuple's alpha_dot with the rates it was collected with (the acting policy's
    recorded bounds, the run's config for random actions), not today's config: a `--set` on train changes
    nothing it trains on (unscaled with today's +-1.0 instead of +-3.0, the actions were 3x too large)."""
    import sqlite3

    first = tmp_path / "a.db"
    out = runner.invoke(app, ["--db", f"sqlite:///{first}", *FAST, "--set", "episode.timeout_s=6.0", "collect",
                              "--controller", "pd", "--worlds", "7,21", "--episodes-per-world", "1",
                              "--updates-per-episode", "3", "--policy", "random", "--protocol", "sync"])
    assert out.exit_code == 0, out.output
    with make_engine(f"sqlite:///{first}").connect() as conn:
        stored = conn.execute(select(Transition.action, Transition.alpha_dot)).all()
    from cbfsac_cli.config import load_config
    from cbfsac_cli.rl.alpha_update import alpha_dot_from_action
    from cbfsac_cli.runtime.params import alpha_bounds

    bounds = alpha_bounds(load_config(), "pd")
    assert stored and all(u is not None and -1.0 <= u <= 1.0 for u, _ in stored)  # what the actor emitted
    assert all(abs(alpha_dot_from_action(u, bounds) - a) < 1e-9 for u, a in stored)
    second = tmp_path / "b.db"
    with sqlite3.connect(first) as source, sqlite3.connect(second) as copy:  # the WAL's pages too
        source.backup(copy)
    weights = []
    for path, changed in ((first, []), (second, ["--set", "zcbf.pd.alpha_dot_min=-1.0",
                                                  "--set", "zcbf.pd.alpha_dot_max=1.0"])):
        trained = runner.invoke(app, ["--db", f"sqlite:///{path}", *FAST, *changed, "train", "--controller", "pd",
                                      "--updates", "5", "--seed", "1"])
        assert trained.exit_code == 0, trained.output
        with make_engine(f"sqlite:///{path}").connect() as conn:
            weights.append(conn.execute(select(Policy.weights).order_by(Policy.version.desc()).limit(1)).scalar_one())
    assert weights[0] == weights[1]


def test_a_policy_acts_with_the_alpha_dot_range_it_recorded(tmp_path: Path) -> None:
    """Acting scales the unit action with the policy's own rates; today's config only for random actions."""
    from cbfsac_cli import worldset
    from cbfsac_cli.config import load_config
    from cbfsac_cli.runtime.execution.pool import EpisodeWorker, Job, WorkerSetup
    from cbfsac_cli.runtime.learning import learner

    trained_with = load_config(overrides=["sac.hidden=[32, 32]"])
    agent = learner.new_agent(trained_with, "pd", seed=0)
    now = load_config(overrides=["zcbf.pd.alpha_dot_min=-1.0", "zcbf.pd.alpha_dot_max=1.0", "zcbf.pd.alpha_max=6.0"])
    worker = EpisodeWorker(WorkerSetup.of(now, {1: agent.state_dict_bytes()}))
    world = worldset.load_project_worlds()[0]
    acting = worker.alpha_schedule(Job(world=world, controller="pd", cbf="sac", trial=0, seed=0, policy_version=1,
                                       explore=True), now)
    random = worker.alpha_schedule(Job(world=world, controller="pd", cbf="sac", trial=0, seed=0, explore=True), now)
    recorded = agent.alpha_bounds
    assert (acting.bounds.alpha_dot_min, acting.bounds.alpha_dot_max) == (recorded.alpha_dot_min,
                                                                          recorded.alpha_dot_max)
    assert acting.bounds.alpha_max == 6.0  # the alpha range itself is today's config
    assert (random.bounds.alpha_dot_min, random.bounds.alpha_dot_max) == (-1.0, 1.0)


#: [s] An episode that finished this little before a job was issued may not have reached the command yet (its
#: result in the pipe): the job cannot depend on it.
RESULT_LATENCY_S = 0.25


def _lag_violations(url: str, max_lag: int) -> list[str]:
    """Episodes that acted with a version paying for fewer than (episodes finished before it was issued) -
    max_lag episodes: the lag --max-lag promises, read from the store (issued_at, finished_at: one machine's
    clock, the local workers')."""
    with make_engine(url).connect() as conn:
        rows = conn.execute(select(Episode.id, Episode.policy_version, Episode.extra)).all()
        paid = {v: m.get("episodes_paid", 0.0) for v, m in conn.execute(select(Policy.version, Policy.metrics))}
    finished = [extra["finished_at"] for _, _, extra in rows]
    bad = []
    for episode_id, version, extra in rows:
        before = sum(t < extra["issued_at"] - RESULT_LATENCY_S for t in finished)
        owed = before - max_lag
        got = 0.0 if version is None else float(paid[version])
        if got < owed:
            bad.append(f"episode {episode_id}: issued after {before} finished, acted with v{version} paying {got}")
    return bad


LAG_K = 400


@pytest.mark.timeout(400)
@pytest.mark.parametrize("max_lag", [0, 1])
def test_max_lag_holds_with_two_workers(tmp_path: Path, max_lag: int) -> None:
    url = f"sqlite:///{tmp_path / 'lag.db'}"
    # K large enough that a round outlasts an episode: the learner lags, and the bound has to hold it back
    out = runner.invoke(app, ["--db", url, *FAST, "--set", f"sac.updates_per_episode={LAG_K}", "collect",
                              "--controller", "pd", "--worlds", "7,21,42", "--episodes-per-world", "2", "--policy",
                              "random", "--workers", "2", "--max-lag", str(max_lag)])
    assert out.exit_code == 0, out.output
    assert _lag_violations(url, max_lag) == []
