"""Replay buffer: exact round trips, the newest-N_d window the learner reads, bookmarks, eviction; on SQLite
and on a real PostgreSQL server."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from sqlalchemy import Engine

from cbfsac_cli.errors import UsageError
from cbfsac_cli.store import (
    STATE_FIELDS,
    count_transitions,
    episode_transitions,
    evict_older_than_newest,
    insert_episode_transitions,
    max_transition_id,
    open_store,
    record_episode,
    start_run,
    transitions_since,
)
from cbfsac_cli.store.models import Episode
from cbfsac_cli.store.replay import load_recent

META = {"world_set": "train", "world_id": 1, "controller": "mpc", "cbf_mode": "sac", "outcome": "success"}


@pytest.fixture(params=["sqlite", "postgresql"])
def engine(request: pytest.FixtureRequest, tmp_path: Path) -> Engine:
    """A new store on each backend (PostgreSQL: a database of the session's throwaway server; its inserts go
    through COPY, its writers through the advisory write lock)."""
    if request.param == "postgresql":
        return open_store(request.getfixturevalue("pg_url"), create=True)
    return open_store(f"sqlite:///{tmp_path / 'replay.db'}", create=True)


def arrays(length: int, first: int = 0, seed: int = 0) -> dict[str, np.ndarray]:
    """Random tuples whose theta is their global index (first, first+1, ...), so samples can be identified."""
    rng = np.random.default_rng(seed)
    s = rng.normal(size=(length, len(STATE_FIELDS)))
    s[:, 0] = np.arange(first, first + length)
    done = np.zeros(length, dtype=bool)
    done[-1] = True
    truncated = rng.random(length) < 0.3
    return {"s": s, "a": rng.normal(size=length), "r": rng.normal(size=length) * 100,
            "s_next": rng.normal(size=(length, len(STATE_FIELDS))) * 1e-7, "done": done,
            "truncated": truncated}


def fill(engine: Engine, episodes: int, length: int) -> list[int]:
    """Record `episodes` episodes of `length` tuples; returns their ids."""
    run = start_run(engine, "collect", "test", {}, "test")
    return [record_episode(engine, run, META | {"trial": k}, arrays(length, k * length, seed=k))
            for k in range(episodes)]


def test_every_column_round_trips_exactly(engine: Engine) -> None:
    data = arrays(257, seed=7)
    (episode,) = [record_episode(engine, start_run(engine, "collect", "t", {}, "t"), META, data)]
    back = episode_transitions(engine, episode)
    np.testing.assert_array_equal(back.step, np.arange(257))
    for name in ("s", "a", "r", "s_next", "done", "truncated"):
        np.testing.assert_array_equal(getattr(back, name), data[name], err_msg=name)
    assert back.done.dtype == bool and back.truncated.dtype == bool


def test_load_recent_is_the_newest_window_of_one_controller_oldest_first(engine: Engine) -> None:
    """A training round's window, read from the raw DBAPI cursor: every value exact, only the newest `newest`
    tuples of episodes matching controller (and robot), ascending ids; a name with a quote is bound, not inlined."""
    run = start_run(engine, "collect", "test", {}, "test")
    kinds = [("mpc", None), ("pd", "jackal"), ("mpc", "o'hare"), ("mpc", None), ("pd", None), ("mpc", "o'hare")]
    recorded = []  # (kind, tuples) in insertion (id) order
    for trial, (controller, robot) in enumerate(kinds):
        data = arrays(40 + trial, 1000 * trial, seed=trial)
        record_episode(engine, run, META | {"trial": trial, "controller": controller, "robot": robot}, data)
        recorded.append(((controller, robot), data))

    def expected(keep: list[tuple[str, str | None]], newest: int) -> dict[str, np.ndarray]:
        parts = [data for kind, data in recorded if kind in keep]
        return {key: np.concatenate([d[key] for d in parts])[-newest:] for key in ("s", "a", "r", "s_next", "done")}

    cases = [(dict(controller="mpc"), [("mpc", None), ("mpc", "o'hare")], 100),
             (dict(controller="mpc", robot="o'hare"), [("mpc", "o'hare")], 10_000),
             (dict(controller="pd"), [("pd", "jackal"), ("pd", None)], 30),
             (dict(), kinds, 120)]
    for filters, keep, newest in cases:
        window = load_recent(engine, newest, **filters)
        want = expected(keep, newest)
        assert window.ids.dtype == np.int64 and np.all(np.diff(window.ids) > 0)
        for key in ("s", "a", "r", "s_next", "done"):
            np.testing.assert_array_equal(getattr(window, key), want[key], err_msg=f"{filters} {key}")
        assert window.done.dtype == bool
    empty = load_recent(engine, 50, controller="none")
    assert empty.ids.size == 0 and empty.s.shape == (0, len(STATE_FIELDS))


def test_bookmarks_for_the_asynchronous_trainer(engine: Engine) -> None:
    assert (count_transitions(engine), max_transition_id(engine)) == (0, 0)
    fill(engine, 2, 100)
    bookmark = max_transition_id(engine)
    assert (count_transitions(engine), bookmark, transitions_since(engine, 0)) == (200, 200, 200)
    fill(engine, 1, 70)
    assert transitions_since(engine, bookmark) == 70


def test_evict_keeps_exactly_the_newest_and_ids_never_reused(engine: Engine) -> None:
    fill(engine, 3, 100)
    assert evict_older_than_newest(engine, 120) == 180
    assert count_transitions(engine) == 120
    np.testing.assert_array_equal(load_recent(engine, 1000).ids, np.arange(181, 301))
    fill(engine, 1, 10)
    assert max_transition_id(engine) == 310


def test_insert_episode_transitions_appends_with_step_offset(engine: Engine) -> None:
    episode = record_episode(engine, start_run(engine, "collect", "t", {}, "t"), META, arrays(5))
    first, second = arrays(3, seed=3), arrays(4, seed=4)
    assert insert_episode_transitions(engine, episode, *first.values()) == 3
    insert_episode_transitions(engine, episode, *second.values())
    back = episode_transitions(engine, episode)
    np.testing.assert_array_equal(back.step, np.arange(12))
    np.testing.assert_array_equal(back.s[5:8], first["s"])
    with engine.connect() as conn:
        table = Episode.__table__
        assert conn.execute(table.select().where(table.c.id == episode)).one().n_transitions == 12
    with pytest.raises(UsageError, match="does not exist"):
        insert_episode_transitions(engine, 999, *first.values())


def test_bad_arrays_are_refused_before_anything_is_written(engine: Engine) -> None:
    run = start_run(engine, "collect", "t", {}, "t")
    bad = arrays(10)
    bad["s"][3, 4] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        record_episode(engine, run, META, bad)
    short = arrays(10)
    short["r"] = short["r"][:9]
    with pytest.raises(ValueError, match="must be"):
        record_episode(engine, run, META, short)
    assert count_transitions(engine) == 0
