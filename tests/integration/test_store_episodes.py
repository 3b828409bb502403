"""Episodes: meta validation, traces, frames for reports, resume keys, and atomicity under SIGKILL."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from sqlalchemy import Engine, func, select

from cbfsac_cli.errors import UsageError
from cbfsac_cli.store import (
    EpisodeKey,
    episodes_frame,
    finished_keys,
    load_trace,
    make_engine,
    open_store,
    record_episode,
    start_run,
)
from cbfsac_cli.store.models import Episode, EpisodeTrace, Transition

META = {"world_set": "test", "world_id": 4, "controller": "pd", "cbf_mode": "const", "outcome": "collision"}
ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def engine(tmp_path: Path) -> Engine:
    return open_store(f"sqlite:///{tmp_path / 'episodes.db'}", create=True)


def test_meta_columns_and_extra_round_trip_through_the_frame(engine: Engine) -> None:
    run = start_run(engine, "eval", "cbfsac eval", {"trials": 5}, "0.1.0")
    meta = META | {"trial": 2, "seed": np.int64(9), "sim_time": 12.5, "path_length": 9.75,
                   "min_clearance": float("nan"), "barn_score": 0.0, "interventions": 14, "infeasible": 1,
                   "solve_ms_median": 0.4, "solve_ms_p99": 1.5, "solve_ms_max": 2.25, "wall_time": 3.0,
                   "policy_version": 3, "robot": "jackal",
                   "extra": {"alpha_mean": np.float32(0.5), "k": [1, 2]}}
    episode = record_episode(engine, run, meta)
    frame = episodes_frame(engine)
    assert len(frame) == 1
    row = frame.iloc[0]
    assert [row[k] for k in ("id", "run_id", "trial", "seed", "n_transitions")] == [episode, run, 2, 9, 0]
    text_columns = ("outcome", "controller", "cbf_mode", "robot")
    assert [row[k] for k in text_columns] == ["collision", "pd", "const", "jackal"]
    assert row["sim_time"] == 12.5 and row["solve_ms_max"] == 2.25 and row["interventions"] == 14
    assert row["min_clearance"] is None or np.isnan(row["min_clearance"])  # NaN is stored as unknown
    assert row["extra"] == {"alpha_mean": 0.5, "k": [1, 2]}


def test_frame_filters_by_run_and_finished_keys_serve_resume(engine: Engine) -> None:
    first, second = (start_run(engine, "eval", "e", {}, "v") for _ in range(2))
    for trial in range(3):
        record_episode(engine, first, META | {"trial": trial})
    record_episode(engine, second, META | {"world_id": 7})
    assert list(episodes_frame(engine, [second])["world_id"]) == [7]
    assert len(episodes_frame(engine, [first, second])) == 4
    assert finished_keys(engine, first) == {EpisodeKey("test", 4, "pd", "const", None, t) for t in range(3)}
    assert finished_keys(engine, 999) == set()


def test_trace_round_trips_and_missing_trace_is_a_usage_error(engine: Engine) -> None:
    run = start_run(engine, "eval", "e", {}, "v")
    trace = {"t": np.arange(50) * 0.1, "x": np.linspace(0, 5, 50), "alpha": np.full(50, 2.0, np.float32)}
    with_trace, without = record_episode(engine, run, META, trace=trace), record_episode(engine, run, META)
    back = load_trace(engine, with_trace)
    assert set(back) == set(trace)
    for key, value in trace.items():
        np.testing.assert_array_equal(back[key], value)
        assert back[key].dtype == value.dtype
    with pytest.raises(UsageError, match="no trace"):
        load_trace(engine, without)


@pytest.mark.parametrize(
    ("change", "message"),
    [({"controller": "lqr"}, "controller must be one of"), ({"outcome": None}, "missing keys"),
     ({"colour": "red"}, "unknown keys"), ({"cbf_mode": "SAC"}, "cbf_mode must be one of")],
)
def test_bad_meta_is_refused(engine: Engine, change: dict, message: str) -> None:
    run = start_run(engine, "eval", "e", {}, "v")
    with pytest.raises(ValueError, match=message):
        record_episode(engine, run, META | change)


def test_unknown_run_is_refused_and_leaves_nothing(engine: Engine) -> None:
    with pytest.raises(UsageError, match="run 42 does not exist"):
        record_episode(engine, 42, META)
    assert episodes_frame(engine).empty


CHILD = textwrap.dedent(
    """
    import sys, time
    import numpy as np
    from sqlalchemy import event
    from cbfsac_cli.store import make_engine, record_episode, start_run

    url, mode = sys.argv[1], sys.argv[2]
    engine = make_engine(url)
    run = start_run(engine, "collect", "crash test", {}, "test")
    meta = {"world_set": "train", "world_id": 0, "controller": "mpc", "cbf_mode": "sac", "outcome": "timeout"}
    rng = np.random.default_rng(0)
    trial = 0
    while True:
        length = int(rng.integers(50, 400))
        data = {"s": rng.normal(size=(length, 9)), "a": rng.normal(size=length), "r": rng.normal(size=length),
                "s_next": rng.normal(size=(length, 9)), "done": np.zeros(length, bool),
                "truncated": np.ones(length, bool)}
        if mode.startswith("count=") and trial == int(mode[6:]):
            break
        if mode == "hang" and trial == 3:
            @event.listens_for(engine, "after_cursor_execute")
            def _hang(conn, cursor, statement, parameters, context, executemany):
                if statement.startswith("INSERT INTO transitions"):
                    print("MID", flush=True)  # tuples written, transaction still open
                    time.sleep(60)
        record_episode(engine, run, meta | {"trial": trial}, data, trace={"t": np.arange(length) * 0.1})
        print("DONE", trial, flush=True)
        trial += 1
    """
)


def _child(url: str, mode: str) -> subprocess.Popen[str]:
    env = os.environ | {"PYTHONPATH": str(ROOT)}
    command = [sys.executable, "-c", CHILD, url, mode]
    return subprocess.Popen(command, stdout=subprocess.PIPE, text=True, env=env)


def _assert_whole_episodes(url: str) -> int:
    """Every episode has exactly its transitions and its trace; no orphans. Returns the episode count."""
    engine = make_engine(url)
    episodes, tuples, traces = Episode.__table__, Transition.__table__, EpisodeTrace.__table__
    with engine.connect() as conn:
        counted = select(tuples.c.episode_id, func.count()).group_by(tuples.c.episode_id)
        per_episode = {k: n for k, n in conn.execute(counted)}
        declared = {k: n for k, n in conn.execute(select(episodes.c.id, episodes.c.n_transitions))}
        traced = set(conn.execute(select(traces.c.episode_id)).scalars())
    assert set(per_episode) <= set(declared), "transitions without their episode"
    assert {k: per_episode.get(k, 0) for k in declared} == declared
    assert traced == set(declared)
    engine.dispose()
    return len(declared)


def test_sigkill_in_the_middle_of_an_episode_transaction_leaves_whole_episodes(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'crash.db'}"
    open_store(url, create=True).dispose()
    child = _child(url, "hang")
    assert child.stdout is not None
    lines = []
    for line in child.stdout:
        lines.append(line.strip())
        if line.startswith("MID"):
            break
    os.kill(child.pid, signal.SIGKILL)
    child.wait(timeout=30)
    child.stdout.close()
    assert lines[-1] == "MID" and lines.count("DONE 2") == 1
    assert _assert_whole_episodes(url) == 3  # the fourth, killed mid-transaction, left nothing behind


def test_sigkill_at_a_random_moment_of_a_recording_loop_leaves_whole_episodes(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'crash2.db'}"
    open_store(url, create=True).dispose()
    child = _child(url, "loop")
    assert child.stdout is not None
    while not child.stdout.readline().startswith("DONE 5"):
        pass
    time.sleep(0.037)  # some way into a later episode
    os.kill(child.pid, signal.SIGKILL)
    child.wait(timeout=30)
    child.stdout.close()
    assert _assert_whole_episodes(url) >= 6


def test_two_processes_recording_at_once_both_succeed(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'shared.db'}"
    open_store(url, create=True).dispose()
    children = [_child(url, "count=15") for _ in range(2)]
    for child in children:
        assert child.wait(timeout=120) == 0  # writers queue on the lock (BEGIN IMMEDIATE), none fails
        assert child.stdout is not None
        child.stdout.close()
    assert _assert_whole_episodes(url) == 30
