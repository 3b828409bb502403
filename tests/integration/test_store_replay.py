"""Replay buffer: exact round trips, uniform sampling from the newest N_d only, bookmarks, eviction; on SQLite
and on a real PostgreSQL server."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.stats import chisquare
from sqlalchemy import Engine, delete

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
    sample_batch,
    sample_ids,
    start_run,
    transitions_since,
)
from cbfsac_cli.store.models import Episode, Transition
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


def test_sample_batch_returns_stored_tuples_without_repeats(engine: Engine) -> None:
    fill(engine, 4, 300)
    batch = sample_batch(engine, 512, 50_000, np.random.default_rng(1))
    assert batch.s.shape == (512, 9) and batch.s_next.shape == (512, 9)
    assert batch.a.shape == batch.r.shape == batch.done.shape == (512,)
    index = batch.s[:, 0].astype(int)
    assert len(set(index)) == 512
    # each sampled row is exactly the stored tuple with that index
    for k in np.unique(index // 300):
        stored, rows = arrays(300, k * 300, seed=int(k)), index // 300 == k
        local = index[rows] - k * 300
        np.testing.assert_array_equal(batch.s[rows], stored["s"][local])
        np.testing.assert_array_equal(batch.s_next[rows], stored["s_next"][local])
        np.testing.assert_array_equal(batch.a[rows], stored["a"][local])
        np.testing.assert_array_equal(batch.r[rows], stored["r"][local])
        np.testing.assert_array_equal(batch.done[rows], stored["done"][local])


def test_sampling_is_uniform_chi_square(engine: Engine) -> None:
    fill(engine, 4, 500)  # 2000 tuples
    rng = np.random.default_rng(2024)
    counts = np.zeros(2000)
    for _ in range(200):
        np.add.at(counts, sample_batch(engine, 256, 2000, rng).s[:, 0].astype(int), 1)
    assert counts.sum() == 200 * 256
    assert chisquare(counts).pvalue > 0.001


def test_sampling_draws_only_from_the_newest_capacity(engine: Engine) -> None:
    fill(engine, 6, 500)  # 3000 tuples, ids 1..3000
    rng = np.random.default_rng(5)
    counts = np.zeros(3000)
    for _ in range(150):
        ids = sample_ids(engine, 200, 1000, rng)
        assert len(np.unique(ids)) == 200
        np.add.at(counts, ids - 1, 1)
    assert counts[:2000].sum() == 0
    assert chisquare(counts[2000:]).pvalue > 0.001


def test_sampling_skips_deleted_rows_and_stays_uniform(engine: Engine) -> None:
    fill(engine, 4, 500)
    table = Transition.__table__
    with engine.begin() as conn:  # punch holes in the window: every third id
        conn.execute(delete(table).where((table.c.id % 3) == 0))
    alive = np.array([i for i in range(1, 2001) if i % 3])
    rng = np.random.default_rng(11)
    counts = np.zeros(2001)
    for _ in range(300):
        batch = sample_batch(engine, 128, 2000, rng)
        index = batch.s[:, 0].astype(int) + 1  # theta holds id - 1
        assert len(set(index)) == 128
        np.add.at(counts, index, 1)
    assert counts[np.setdiff1d(np.arange(1, 2001), alive)].sum() == 0
    assert chisquare(counts[alive]).pvalue > 0.001


def test_sampling_refuses_an_empty_or_too_small_buffer(engine: Engine) -> None:
    rng = np.random.default_rng(0)
    with pytest.raises(UsageError, match="empty"):
        sample_batch(engine, 8, 100, rng)
    fill(engine, 1, 50)
    with pytest.raises(UsageError, match="fewer than a batch of 64"):
        sample_batch(engine, 64, 100, rng)
    with pytest.raises(UsageError, match="fewer than a batch"):
        sample_batch(engine, 40, 30, rng)  # capacity 30 < batch 40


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
    ids = sample_ids(engine, 120, 120, np.random.default_rng(0))
    np.testing.assert_array_equal(ids, np.arange(181, 301))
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
