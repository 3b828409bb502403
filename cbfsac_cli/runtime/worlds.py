"""Resolving a world spec to worlds: the project's own worlds (sets `own`/`static`, `dynamic`) from package
data, any other set from the store."""

from __future__ import annotations

from collections.abc import Callable

from sqlalchemy.engine import Engine

from cbfsac_cli import worldset
from cbfsac_cli.errors import UsageError
from cbfsac_cli.geometry.world import World
from cbfsac_cli.store import worlds as world_store


def needs_store(set_name: str) -> bool:
    """Whether a set lives in a store: every set but the project's own (worldset.PROJECT_SETS)."""
    return worldset.project_family(set_name) is None


def set_splits(set_name: str, engine: Engine | None) -> dict[str, list[int]] | None:
    """The named splits of a set (None when it has none); both families of the project's worlds share one."""
    if not needs_store(set_name):
        return worldset.project_split()
    assert engine is not None
    splits: dict[str, list[int]] = {}
    for world_id, split in world_store.world_splits(engine, set_name).items():
        if split is not None:
            splits.setdefault(split, []).append(world_id)
    return splits or None


def load_set(set_name: str, engine: Engine | None) -> list[World]:
    """Every world of a set, by id: `own`/`static` and `dynamic` from package data, others from the store.

    Takes the set name a World carries (an episode's `world_set`: own, dynamic, barn ...) as well as a spec's.
    """
    if not needs_store(set_name):
        return worldset.load_project_set(set_name)
    if engine is None:
        raise UsageError(f"world set {set_name!r} lives in a store: open one with --db")
    return world_store.load_world_set(engine, set_name)


def resolve(spec: str, engine_factory: Callable[[], Engine] | None) -> list[World]:
    """The worlds a spec names, e.g. `test`, `own:0-49`, `static:train`, `dynamic:val`, `barn:all`, `barn:3,7`.

    engine_factory opens the store lazily: the project's own worlds (either family) need none.
    """
    set_name, selector = worldset.parse_world_spec(spec)
    engine = engine_factory() if needs_store(set_name) and engine_factory else None
    return worldset.select_worlds(load_set(set_name, engine), set_splits(set_name, engine), selector)
