"""Resolving a world spec to worlds: the project's own set from package data, any other set from the store."""

from __future__ import annotations

from collections.abc import Callable

from sqlalchemy.engine import Engine

from cbfsac_cli import worldset
from cbfsac_cli.errors import UsageError
from cbfsac_cli.geometry.world import World
from cbfsac_cli.store import worlds as world_store


def set_splits(set_name: str, engine: Engine | None) -> dict[str, list[int]] | None:
    """The named splits of a set (None when it has none)."""
    if set_name == worldset.OWN_SET:
        return worldset.project_split()
    assert engine is not None
    splits: dict[str, list[int]] = {}
    for world_id, split in world_store.world_splits(engine, set_name).items():
        if split is not None:
            splits.setdefault(split, []).append(world_id)
    return splits or None


def load_set(set_name: str, engine: Engine | None) -> list[World]:
    """Every world of a set, by id."""
    if set_name == worldset.OWN_SET:
        return worldset.load_project_worlds()
    if engine is None:
        raise UsageError(f"world set {set_name!r} lives in a store: open one with --db")
    return world_store.load_world_set(engine, set_name)


def resolve(spec: str, engine_factory: Callable[[], Engine] | None) -> list[World]:
    """The worlds a spec names, e.g. `test`, `own:0-49`, `barn:all`, `barn:3,7`.

    engine_factory opens the store lazily: the project's own set needs none.
    """
    set_name, selector = worldset.parse_world_spec(spec)
    engine = engine_factory() if set_name != worldset.OWN_SET and engine_factory else None
    return worldset.select_worlds(load_set(set_name, engine), set_splits(set_name, engine), selector)
