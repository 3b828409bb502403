"""World specs (`SET:SELECTOR`) and selecting worlds of a set."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from cbfsac_cli.errors import UsageError
from cbfsac_cli.geometry.world import World
from cbfsac_cli.worldset import parse_world_spec, select_worlds


@pytest.mark.parametrize(
    ("spec", "expected"),
    [
        ("own:train", ("own", "train")),
        ("barn:test", ("barn", "test")),
        ("barn:all", ("barn", "all")),
        ("barn:3,7,12", ("barn", [3, 7, 12])),
        ("barn:0-4", ("barn", [0, 1, 2, 3, 4])),
        ("barn:1-3,9", ("barn", [1, 2, 3, 9])),
        ("barn: 9 , 1-2 ,9", ("barn", [9, 1, 2])),
        ("train", ("own", "train")),
        ("all", ("own", "all")),
        ("12", ("own", [12])),
        ("5-5", ("own", [5])),
        ("barn", ("barn", "all")),  # a bare set name is the whole set
        (" own ", ("own", "all")),
    ],
)
def test_valid_specs(spec: str, expected: tuple[str, object]) -> None:
    assert parse_world_spec(spec) == expected


@pytest.mark.parametrize(
    "spec", ["", "barn:", "barn:x", "barn:3-", "barn:-3", "barn:5-2", "barn:1,,2", "tset", ":train", "a b:1", "1.5"]
)
def test_bad_specs_name_spec_and_forms(spec: str) -> None:
    with pytest.raises(UsageError) as info:
        parse_world_spec(spec)
    assert repr(spec) in str(info.value) and "SET:0-49" in str(info.value)
    assert info.value.exit_code == 2


def test_default_set() -> None:
    assert parse_world_spec("3", default_set="barn") == ("barn", [3])


@given(st.lists(st.tuples(st.integers(0, 400), st.integers(0, 5)), min_size=1, max_size=6))
def test_ranges_round_trip(items: list[tuple[int, int]]) -> None:
    text = ",".join(f"{lo}-{lo + span}" if span else str(lo) for lo, span in items)
    expected = list(dict.fromkeys(i for lo, span in items for i in range(lo, lo + span + 1)))
    assert parse_world_spec(f"myset:{text}") == ("myset", expected)


def tiny_set(ids: list[int]) -> list[World]:
    empty = np.zeros((30, 30), dtype=np.uint8)
    path = np.array([[15, 0], [15, 0], [15, 1]])
    return [World("s", i, empty, empty, path) for i in ids]


def test_select_worlds() -> None:
    worlds = tiny_set([0, 1, 2, 5])
    split = {"train": [1], "test": [5, 0]}
    assert [w.world_id for w in select_worlds(worlds, split, "all")] == [0, 1, 2, 5]
    assert [w.world_id for w in select_worlds(worlds, split, "test")] == [5, 0]
    assert [w.world_id for w in select_worlds(worlds, None, [2, 0])] == [2, 0]


def test_select_worlds_errors() -> None:
    worlds = tiny_set([0, 1, 2])
    with pytest.raises(UsageError, match="unknown world id.*7"):
        select_worlds(worlds, None, [1, 7])
    with pytest.raises(UsageError, match="has no 'train' split"):
        select_worlds(worlds, None, "train")
    with pytest.raises(UsageError, match="has no 'test' split"):
        select_worlds(worlds, {"train": [0]}, "test")
