"""collect -> train -> eval through the CLI, policy export, and a collector beside an asynchronous watcher."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from sqlalchemy import func, select
from typer.testing import CliRunner

from cbfsac_cli.cli.main import app
from cbfsac_cli.store import make_engine
from cbfsac_cli.store.models import Episode, Policy, Run, Transition

runner = CliRunner()
FAST = ["--set", "sac.batch_size=32", "--set", "episode.timeout_s=15.0", "--set", "sac.hidden=[32, 32]"]


def _url(tmp_path: Path) -> str:
    return f"sqlite:///{tmp_path / 'learn.db'}"


def test_collect_train_eval_export_on_two_worlds(tmp_path: Path) -> None:
    base = ["--db", _url(tmp_path), *FAST]
    collected = runner.invoke(app, [*base, "collect", "--controller", "pd", "--worlds", "7,21",
                                    "--episodes-per-world", "1", "--updates-per-episode", "5", "--policy", "random"])
    assert collected.exit_code == 0, collected.output
    assert "collected 2 episodes" in collected.output
    trained = runner.invoke(app, [*base, "train", "--controller", "pd", "--updates", "10", "--seed", "1"])
    assert trained.exit_code == 0, trained.output
    listed = json.loads(runner.invoke(app, [*base, "policy", "list", "--json"]).output)
    newest = listed[-1]
    assert newest["controller"] == "pd" and newest["parent"] == listed[-2]["version"]
    evaluated = runner.invoke(app, [*base, "eval", "--controller", "pd", "--cbf", "sac", "--worlds", "7,21", "--json"])
    assert evaluated.exit_code == 0, evaluated.output
    summary = json.loads(evaluated.stdout.strip().splitlines()[-1])
    assert summary["episodes"] == 2
    engine = make_engine(_url(tmp_path))
    with engine.connect() as conn:
        versions = conn.execute(select(Episode.policy_version).where(Episode.cbf_mode == "sac",
                                                                     Episode.run_id == summary["eval_run_id"]))
        assert {v for (v,) in versions} == {newest["version"]}
    refused = runner.invoke(app, [*base, "policy", "export", "latest", "--out", str(tmp_path / "actor.pt")])
    assert refused.exit_code == 2 and "FILE.pt2" in refused.stderr  # torch.export.load wants the suffix
    out = tmp_path / "actor.pt2"
    exported = runner.invoke(app, [*base, "policy", "export", "latest", "--out", str(out)])
    assert exported.exit_code == 0, exported.output
    actor = torch.export.load(str(out)).module()
    alpha_dot = actor(torch.zeros(1, 9))
    assert alpha_dot.shape == (1, 1)
    assert -4.0 <= alpha_dot.item() <= 4.0  # PD alpha_dot bounds


def test_train_without_enough_data_says_what_to_do(tmp_path: Path) -> None:
    base = ["--db", _url(tmp_path), *FAST]
    assert runner.invoke(app, [*base, "db", "upgrade"]).exit_code == 0
    result = runner.invoke(app, [*base, "train", "--controller", "mpc", "--updates", "3"])
    assert result.exit_code == 2 and "collect more first" in result.stderr


def _cli(tmp_path: Path, *args: str) -> subprocess.Popen[str]:
    cmd = [sys.executable, "-m", "cbfsac_cli.cli.main", "--db", _url(tmp_path), *FAST, *args]
    # SIGINT as a terminal leaves it: a test runner started in the background (nohup, CI) ignores SIGINT, its
    # children inherit SIG_IGN, and a watcher sent SIGINT never stops (the likely cause of two watcher timeouts
    # seen once on a clean clone run in the background).
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"},
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


@pytest.mark.timeout(420)
def test_collector_and_watcher_share_one_sqlite_file(tmp_path: Path) -> None:
    assert runner.invoke(app, ["--db", _url(tmp_path), "db", "upgrade"]).exit_code == 0
    watcher = _cli(tmp_path, "train", "--controller", "pd", "--watch", "--every", "40", "--updates", "5",
                   "--poll", "0.2", "--seed", "0")
    time.sleep(3.0)  # let the watcher start polling first
    collector = _cli(tmp_path, "collect", "--controller", "pd", "--worlds", "7,14,21", "--episodes-per-world", "1",
                     "--updates-per-episode", "0", "--policy", "latest")
    c_out, c_err = collector.communicate(timeout=200)
    assert collector.returncode == 0, c_err
    deadline = time.time() + 30
    engine = make_engine(_url(tmp_path))
    while time.time() < deadline:  # give the watcher time to see the last tuples
        with engine.connect() as conn:
            if conn.execute(select(func.count()).select_from(Policy)).scalar_one() >= 1:
                break
        time.sleep(0.5)
    watcher.send_signal(signal.SIGINT)
    # Generous: on a loaded machine the watcher may be mid-round or waiting on the store's busy timeout.
    w_out, w_err = watcher.communicate(timeout=150)
    assert watcher.returncode == 0, w_err
    for text in (c_err, w_err):
        assert "database is locked" not in text and "Traceback" not in text
    assert "policy v1" in w_out
    with engine.connect() as conn:
        n_episodes = conn.execute(select(func.count()).select_from(Episode)).scalar_one()
        claimed = conn.execute(select(func.sum(Episode.n_transitions))).scalar_one()
        rows = conn.execute(select(func.count()).select_from(Transition)).scalar_one()
        distinct = conn.execute(select(func.count(func.distinct(
            Transition.episode_id * 100000 + Transition.step)))).scalar_one()
    assert n_episodes == 3
    assert rows == claimed == distinct  # no transition lost, none duplicated


def _stored(url: str) -> tuple[list[tuple], list[bytes]]:
    """(every transition's (world, trial, step, alpha_dot, r, done) in store order, every policy's weights)."""
    engine = make_engine(url)
    with engine.connect() as conn:
        rows = conn.execute(select(Episode.world_id, Episode.trial, Transition.step, Transition.alpha_dot,
                                   Transition.reward, Transition.done)
                            .join(Episode, Transition.episode_id == Episode.id).order_by(Transition.id)).all()
        blobs = [b for (b,) in conn.execute(select(Policy.weights).order_by(Policy.version))]
    return [tuple(r) for r in rows], blobs


@pytest.mark.timeout(600)
def test_parallel_collection_is_reproducible(tmp_path: Path) -> None:
    """`collect --workers 2 --protocol sync` twice: identical transitions in identical order, identical policies
    (the episodes were stored, and fed the replay window, in completion order: 448 and 449 transitions, other
    tensors). The asynchronous protocol is not reproducible (test_collect_async.py)."""
    results = []
    for name in ("a", "b"):
        url = f"sqlite:///{tmp_path / f'{name}.db'}"
        out = runner.invoke(app, ["--db", url, *FAST, "--set", "episode.timeout_s=6.0", "collect", "--controller",
                                  "pd", "--worlds", "7,14,21,28", "--episodes-per-world", "1",
                                  "--updates-per-episode", "3", "--policy", "random", "--workers", "2",
                                  "--protocol", "sync"])
        assert out.exit_code == 0, out.output
        results.append(_stored(url))
    (rows_a, blobs_a), (rows_b, blobs_b) = results
    assert rows_a and len(blobs_a) >= 2
    assert rows_a == rows_b
    assert blobs_a == blobs_b


def test_a_collector_on_latest_follows_the_versions_a_learner_publishes(tmp_path: Path) -> None:
    """--policy latest --updates-per-episode 0: each wave acts with the newest version (all 22 episodes of a
    collector beside a watcher that published v1-v3 acted with no policy before)."""
    from cbfsac_cli import worldset
    from cbfsac_cli.config import load_config
    from cbfsac_cli.runtime.execution.pool import WorkerSetup
    from cbfsac_cli.runtime.learning import learner
    from cbfsac_cli.runtime.learning.collect import CollectPlan, collect
    from cbfsac_cli.store import runs, schema

    cfg = load_config(overrides=["episode.timeout_s=3.0", "sac.hidden=[32, 32]"])
    engine = schema.open_store(f"sqlite:///{tmp_path / 'follow.db'}", create=True)
    agent = learner.new_agent(cfg, "pd", seed=0)
    first = learner.save_agent(engine, agent, None, 0, "pd", {}, None)
    worlds = worldset.load_project_worlds()[:3]
    plan = CollectPlan(controller="pd", worlds=worlds, episodes_per_world=1, policy="latest", updates=0, workers=1,
                       seed=0)
    run_id = runs.start_run(engine, "collect", "test", cfg.to_json(), "test")
    published, switched = [], []

    def learner_publishes(job: object, meta: dict[str, object]) -> None:  # a watcher beside the collector
        published.append(learner.save_agent(engine, agent, published[-1] if published else first, 0, "pd", {},
                                            None))

    collect(engine, cfg, WorkerSetup.of(cfg), plan, run_id, on_episode=learner_publishes, on_policy=switched.append)
    with engine.connect() as conn:
        acted = [v for (v,) in conn.execute(select(Episode.policy_version).where(Episode.run_id == run_id)
                                            .order_by(Episode.id))]
    assert acted == [first, published[0], published[1]]
    assert switched == published[:2]


@pytest.mark.timeout(300)
def test_one_learner_per_controller_a_training_collector_beside_a_watcher_is_refused(tmp_path: Path) -> None:
    """Two learners on one store built interleaved lineages; now the second is refused, naming the first, and
    a collector that only collects may still run beside it."""
    url = _url(tmp_path)
    assert runner.invoke(app, ["--db", url, "db", "upgrade"]).exit_code == 0
    watcher = _cli(tmp_path, "train", "--controller", "pd", "--watch", "--every", "1000", "--poll", "0.2")
    try:
        engine = make_engine(url)
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            with engine.connect() as conn:
                if conn.execute(select(func.count()).select_from(Run).where(Run.kind == "train")).scalar_one():
                    break
            time.sleep(0.2)
        base = ["--db", url, *FAST, "--set", "episode.timeout_s=3.0", "collect", "--controller", "pd", "--worlds",
                "7", "--episodes-per-world", "1", "--policy", "random"]
        refused = runner.invoke(app, [*base, "--updates-per-episode", "3"])
        assert refused.exit_code == 2 and "is already the pd learner on this store" in refused.output
        allowed = runner.invoke(app, [*base, "--updates-per-episode", "0"])
        assert allowed.exit_code == 0, allowed.output
    finally:
        watcher.send_signal(signal.SIGINT)
        watcher.communicate(timeout=60)


def test_a_superseded_version_keeps_only_what_acting_needs(tmp_path: Path) -> None:
    """Full training state (critics, targets, optimisers) stays with the newest version of a lineage; its parent
    keeps the actor: the same actions, a fraction of the bytes, and a clear refusal to train from it."""
    import numpy as np

    from cbfsac_cli.config import load_config
    from cbfsac_cli.errors import UsageError
    from cbfsac_cli.runtime.learning import learner
    from cbfsac_cli.store import load_policy, schema

    cfg = load_config()
    engine = schema.open_store(f"sqlite:///{tmp_path / 'slim.db'}", create=True)
    agent = learner.new_agent(cfg, "mpc", seed=0)
    first = learner.save_agent(engine, agent, None, 0, "mpc", {}, None)
    full_bytes = len(load_policy(engine, first)[1])
    second = learner.save_agent(engine, agent, first, 0, "mpc", {}, None)
    assert len(load_policy(engine, second)[1]) == full_bytes  # the head keeps everything
    assert len(load_policy(engine, first)[1]) < full_bytes / 4  # 0.28 of 1.40 MB (untrained: no Adam moments)
    _, old, _ = learner.load_agent(engine, first)
    s = np.random.default_rng(0).normal(size=(4, 9))
    np.testing.assert_array_equal(old.act(s, deterministic=True), agent.act(s, deterministic=True))
    with pytest.raises(UsageError, match=f"policy version {first} was superseded"):
        learner.load_agent(engine, first, for_training=True)
    assert learner.load_agent(engine, second, for_training=True)[1].trainable
