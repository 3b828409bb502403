"""World sets in the store: exact round trip, splits, and all-or-nothing saves."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from sqlalchemy import Engine

from cbfsac_cli.errors import UsageError
from cbfsac_cli.geometry.world import World
from cbfsac_cli.store import (
    delete_world_set,
    load_world_set,
    open_store,
    save_world_set,
    world_sets,
    world_splits,
)
from cbfsac_cli.store import worlds as worlds_module


@pytest.fixture
def engine(tmp_path: Path) -> Engine:
    return open_store(f"sqlite:///{tmp_path / 'worlds.db'}", create=True)


def world(world_id: int, set_name: str = "gen") -> World:
    rng = np.random.default_rng(world_id)
    grid = (rng.random((30, 30)) < 0.2).astype(np.uint8)
    cspace = np.maximum(grid, np.roll(grid, 1, axis=0))
    path = np.column_stack([np.full(30, 15), np.arange(30)])
    metrics = np.array([1.5, 2.0, np.nan, 0.25, 1.1])
    return World(set_name, world_id, grid, cspace, path, metrics, fill=0.15, smoothing=world_id % 4)


def test_world_set_round_trips_exactly(engine: Engine) -> None:
    saved = [world(i) for i in (3, 1, 2)]
    assert save_world_set(engine, "barn", saved, {1: "train", 2: "test"}) == 3
    loaded = load_world_set(engine, "barn")
    assert [w.world_id for w in loaded] == [1, 2, 3]
    for original, back in zip(sorted(saved, key=lambda w: w.world_id), loaded, strict=True):
        assert back.set_name == "barn" and back.key == f"barn:{original.world_id}"
        assert back.grid.dtype == np.uint8 and back.grid.shape == (30, 30)
        np.testing.assert_array_equal(back.grid, original.grid)
        np.testing.assert_array_equal(back.cspace, original.cspace)
        np.testing.assert_array_equal(back.path, original.path)
        np.testing.assert_array_equal(back.metrics, original.metrics)  # NaN stays NaN
        assert (back.fill, back.smoothing) == (original.fill, original.smoothing)
    assert world_splits(engine, "barn") == {1: "train", 2: "test", 3: None}
    assert [w.world_id for w in load_world_set(engine, "barn", split="test")] == [2]
    assert world_sets(engine) == [("barn", 3)]


def test_existing_set_needs_replace(engine: Engine) -> None:
    save_world_set(engine, "s", [world(1)])
    with pytest.raises(UsageError, match="already exists"):
        save_world_set(engine, "s", [world(2)])
    save_world_set(engine, "s", [world(5), world(6)], replace=True)
    assert [w.world_id for w in load_world_set(engine, "s")] == [5, 6]


def test_a_failing_world_leaves_nothing_half_imported(engine: Engine) -> None:
    broken = World("gen", 9, np.zeros((30, 30), np.uint8), np.zeros((29, 30), np.uint8), np.zeros((0, 2)))
    with pytest.raises(UsageError, match="gen2:9"):
        save_world_set(engine, "gen2", [world(1), world(2), broken, world(4)])
    assert world_sets(engine) == []


def test_a_failed_replace_keeps_the_old_set(engine: Engine, monkeypatch: pytest.MonkeyPatch) -> None:
    save_world_set(engine, "keep", [world(1), world(2)], {1: "train"})
    original = worlds_module._world_values
    calls = []

    def failing(world_: World, name: str, split: str | None) -> dict:
        calls.append(world_.world_id)
        if len(calls) == 3:  # after the old rows were deleted inside the transaction
            raise RuntimeError("disk on fire")
        return original(world_, name, split)

    monkeypatch.setattr(worlds_module, "_world_values", failing)
    with pytest.raises(RuntimeError, match="disk on fire"):
        save_world_set(engine, "keep", [world(7), world(8), world(9)], replace=True)
    monkeypatch.undo()
    assert [w.world_id for w in load_world_set(engine, "keep")] == [1, 2]
    assert world_splits(engine, "keep") == {1: "train", 2: None}


@pytest.mark.parametrize(
    ("splits", "message"), [({5: "train"}, "unknown world ids"), ({1: "validation"}, "splits")]
)
def test_bad_splits_are_refused(engine: Engine, splits: dict, message: str) -> None:
    with pytest.raises(UsageError, match=message):
        save_world_set(engine, "s", [world(1)], splits)


def test_duplicate_ids_and_unknown_sets(engine: Engine) -> None:
    with pytest.raises(UsageError, match="more than once"):
        save_world_set(engine, "dup", [world(1), world(1)])
    with pytest.raises(UsageError, match="not in the store"):
        load_world_set(engine, "nope")
    with pytest.raises(UsageError, match="not in the store"):
        world_splits(engine, "nope")
    save_world_set(engine, "gone", [world(1)])
    assert delete_world_set(engine, "gone") == 1
    assert world_sets(engine) == []
