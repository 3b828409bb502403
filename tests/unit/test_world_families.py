"""The project's splits (train / val / test) and world families (static = own, dynamic)."""

from __future__ import annotations

import numpy as np
import pytest

from cbfsac_cli import worldset
from cbfsac_cli.errors import UsageError
from cbfsac_cli.geometry import generator as gen
from cbfsac_cli.geometry.world import World
from cbfsac_cli.runtime import worlds as world_runtime

# The split as committed before val existed: results stored on these worlds depend on them, ids and order.
TRAIN_BEFORE_VAL = [0, 4, 16, 27, 33, 45, 53, 63, 67, 70, 78, 81, 94, 95, 106, 109, 120, 135, 139, 141, 143, 153, 154,
                    170, 172, 193, 197, 198, 201, 212, 218, 233, 237, 242, 256, 257, 266, 275, 294, 296]
TEST_BEFORE_VAL = [2, 14, 21, 24, 25, 42, 44, 48, 54, 56, 62, 64, 84, 86, 92, 97, 101, 117, 119, 124, 127, 132, 142,
                   147, 149, 157, 160, 161, 171, 177, 178, 181, 186, 207, 209, 213, 220, 222, 225, 227, 234, 235, 250,
                   252, 263, 272, 282, 287, 290, 297]
PAIRS = np.arange(gen.N_WORLDS) // gen.WORLDS_PER_PAIR


@pytest.fixture(scope="module")
def difficulty() -> np.ndarray:
    return gen.difficulty_scores(np.stack([w.metrics for w in worldset.load_project_worlds()]))


def test_split_names_and_train_test_unchanged() -> None:
    assert worldset.SPLIT_NAMES == ("train", "val", "test")
    split = worldset.project_split()
    assert list(split) == ["train", "val", "test"]
    assert split["train"][:5] == [0, 4, 16, 27, 33] and split["test"][:5] == [2, 14, 21, 24, 25]
    assert split["train"] == TRAIN_BEFORE_VAL and split["test"] == TEST_BEFORE_VAL


def test_val_is_50_unused_worlds_even_per_pair() -> None:
    split = worldset.project_split()
    val = split["val"]
    assert len(val) == len(set(val)) == gen.N_VAL == 50 and val == sorted(val)
    assert not set(val) & (set(split["train"]) | set(split["test"])) and set(val) <= set(range(gen.N_WORLDS))
    counts = np.bincount(PAIRS[val], minlength=len(gen.PARAMETER_PAIRS))
    assert sorted(counts.tolist()) == [4] * 10 + [5] * 2  # 50 over 12 pairs: 4 each, the remainder to 2 pairs


def test_val_takes_one_world_per_difficulty_stratum(difficulty: np.ndarray) -> None:
    split = worldset.project_split()
    taken = set(split["train"]) | set(split["test"])
    val = set(split["val"])
    for pair in range(len(gen.PARAMETER_PAIRS)):
        free = [k for k in range(gen.N_WORLDS) if PAIRS[k] == pair and k not in taken]
        ranked = np.array(free)[np.argsort(difficulty[free], kind="stable")]
        k = len(val & set(free))
        assert [len(val & set(stratum.tolist())) for stratum in np.array_split(ranked, k)] == [1] * k


def test_the_manifest_split_is_the_rule_drawn_again(difficulty: np.ndarray) -> None:
    """Deterministic: the script's rule on the shipped metrics gives the shipped split, twice."""
    seed = worldset.project_manifest()["seed"]
    assert gen.project_splits(seed, difficulty, PAIRS) == worldset.project_split()
    assert gen.project_splits(seed, difficulty, PAIRS) == gen.project_splits(seed, difficulty, PAIRS)
    assert gen.project_splits(seed + 1, difficulty, PAIRS)["val"] != worldset.project_split()["val"]
    assert "val" in worldset.project_manifest()["split_rule"]


def test_stratified_pick_skips_taken_worlds() -> None:
    difficulty = np.arange(300, dtype=float)
    groups = np.arange(300) // 25
    first = gen.stratified_split(difficulty, groups, np.random.default_rng(0))
    taken = first["train"] + first["test"]
    val = gen.stratified_pick(difficulty, groups, np.random.default_rng(1), 50, taken)
    assert len(val) == 50 and not set(val) & set(taken)
    assert val == gen.stratified_pick(difficulty, groups, np.random.default_rng(1), 50, taken)
    with pytest.raises(ValueError, match="fewer than"):
        gen.stratified_pick(difficulty[:25], groups[:25], np.random.default_rng(0), 20, taken=range(10))


@pytest.mark.parametrize("split", ["train", "val", "test", "all"])
def test_dynamic_family_is_the_static_grids_renamed(split: str) -> None:
    static = world_runtime.resolve(split, None)
    dynamic = world_runtime.resolve(f"dynamic:{split}", None)
    assert [w.world_id for w in dynamic] == [w.world_id for w in static]
    assert all(w.set_name == "dynamic" and w.family == "dynamic" for w in dynamic)
    assert all(w.set_name == "own" and w.family == "static" for w in static)
    assert dynamic[0].key == f"dynamic:{dynamic[0].world_id}"
    for d, s in zip(dynamic, static, strict=True):
        assert (d.grid == s.grid).all() and (d.cspace == s.cspace).all() and (d.path == s.path).all()
        assert (d.metrics == s.metrics).all() and (d.fill, d.smoothing) == (s.fill, s.smoothing)


def test_static_is_own() -> None:
    for spec in ("test", "val", "3,7"):
        plain = world_runtime.resolve(spec, None)
        for alias in (f"static:{spec}", f"own:{spec}"):
            named = world_runtime.resolve(alias, None)
            assert [w.key for w in named] == [w.key for w in plain]
            assert all((a.grid == b.grid).all() and a.family == "static" for a, b in zip(named, plain, strict=True))
    assert [w.key for w in world_runtime.resolve("dynamic:3,7", None)] == ["dynamic:3", "dynamic:7"]
    assert len(world_runtime.resolve("dynamic", None)) == len(world_runtime.resolve("static", None)) == 300


def test_an_episodes_world_set_reloads_without_a_store() -> None:
    """Episodes record (world_set, world_id): both families' set names load back from package data."""
    for name, family in (("own", "static"), ("static", "static"), ("dynamic", "dynamic")):
        worlds = {w.world_id: w for w in world_runtime.load_set(name, None)}
        assert worlds[12].family == family and world_runtime.set_splits(name, None) == worldset.project_split()
    assert world_runtime.load_set("dynamic", None)[12].key == "dynamic:12"
    with pytest.raises(UsageError, match="lives in a store"):
        world_runtime.load_set("barn", None)


@pytest.mark.parametrize(("spec", "expected"), [
    ("val", ("own", "val")), ("dynamic:val", ("dynamic", "val")), ("static:train", ("static", "train")),
    ("dynamic", ("dynamic", "all")), ("dynamic:3,7", ("dynamic", [3, 7])), ("barn:val", ("barn", "val")),
])
def test_family_specs_parse(spec: str, expected: tuple[str, object]) -> None:
    assert worldset.parse_world_spec(spec) == expected


@pytest.mark.parametrize("spec", ["dynamic:vall", "static:tset", "vall", "own:trian"])
def test_a_typo_of_a_split_names_the_split_meant(spec: str) -> None:
    with pytest.raises(UsageError, match="did you mean") as info:
        world_runtime.resolve(spec, None)
    assert repr(spec) in str(info.value) and "SET:val" in str(info.value) and info.value.exit_code == 2


def test_unknown_split_errors_list_val() -> None:
    with pytest.raises(UsageError, match="selectors are train, val, test, all or ids"):
        worldset.parse_world_spec("dynamic:hard")
    empty = np.zeros((30, 30), dtype=np.uint8)
    worlds = [World("barn", 0, empty, empty, np.array([[15, 0], [15, 1]]))]
    with pytest.raises(UsageError, match="has no 'val' split"):
        worldset.select_worlds(worlds, {"train": [0]}, "val")


def test_world_family_field() -> None:
    empty = np.zeros((30, 30), dtype=np.uint8)
    path = np.array([[15, 0], [15, 1]])
    assert World("barn", 0, empty, empty, path).family == "static"
    assert World("x", 0, empty, empty, path, family="dynamic").family == "dynamic"
    with pytest.raises(ValueError, match="family"):
        World("x", 0, empty, empty, path, family="moving")
    with pytest.raises(ValueError, match="unknown world family"):
        worldset.load_project_worlds("moving")


def test_the_gym_env_reads_either_family_from_a_spec() -> None:
    pytest.importorskip("gymnasium")
    from cbfsac_cli.gym.env import _worlds

    assert [(w.key, w.family) for w in _worlds("dynamic:3,7")] == [("dynamic:3", "dynamic"), ("dynamic:7", "dynamic")]
    assert [w.key for w in _worlds("static:val")] == [f"own:{i}" for i in worldset.project_split()["val"]]
    with pytest.raises(ValueError, match="only the project's own sets"):
        _worlds("barn:1")
