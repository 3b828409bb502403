"""World sets kept inside the store (imported BARN sets or the project's own), so a store is self-contained.

Blobs are raw C-order bytes: grid and cspace uint8 (rows, cols), path int16 (n, 2) (row, col) cells.
The five BARN metrics are REAL columns (NULL where unknown, NaN in the World).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from sqlalchemy import Connection, Engine, delete, func, select

from cbfsac_cli.errors import UsageError
from cbfsac_cli.geometry.world import METRIC_NAMES, World
from cbfsac_cli.store.engine import write_scope
from cbfsac_cli.store.models import WorldRow

_W = WorldRow.__table__
SPLITS: tuple[str, ...] = ("train", "test")
_INT16 = np.iinfo(np.int16)


def _cells(array: np.ndarray, what: str, key: str) -> np.ndarray:
    """A 2-D 0/1 grid as uint8; raises UsageError naming the world otherwise."""
    grid = np.asarray(array)
    if grid.ndim != 2 or grid.size == 0 or not np.isin(grid, (0, 1)).all():
        raise UsageError(f"world {key}: {what} must be a non-empty 2-D 0/1 grid, got shape {grid.shape}")
    return grid.astype(np.uint8)


def _world_values(world: World, name: str, split: str | None) -> dict[str, Any]:
    """Column values of one world; raises UsageError for anything malformed."""
    key = f"{name}:{world.world_id}"
    grid, cspace = _cells(world.grid, "grid", key), _cells(world.cspace, "cspace", key)
    path, metrics = np.asarray(world.path), np.asarray(world.metrics, dtype=np.float64).reshape(-1)
    if cspace.shape != grid.shape:
        raise UsageError(f"world {key}: cspace {cspace.shape} differs from grid {grid.shape}")
    if path.ndim != 2 or path.shape[1] != 2 or (path.size and (path.min() < 0 or path.max() > _INT16.max)):
        raise UsageError(f"world {key}: path must be (n, 2) non-negative cells, got shape {path.shape}")
    if metrics.shape != (len(METRIC_NAMES),):
        raise UsageError(f"world {key}: metrics must hold {len(METRIC_NAMES)} values, got {metrics.shape}")
    if not 0 <= int(world.world_id) < 2**31:
        raise UsageError(f"world {key}: world_id must be a non-negative 32-bit integer")
    values: dict[str, Any] = {"set_name": name, "world_id": int(world.world_id), "split": split}
    values |= {"rows": grid.shape[0], "cols": grid.shape[1]}
    values |= {"grid": grid.tobytes(), "cspace": cspace.tobytes()}
    values["path"] = path.astype(np.int16).tobytes()
    values |= {m: (None if np.isnan(x) else float(x)) for m, x in zip(METRIC_NAMES, metrics, strict=True)}
    values["fill"] = None if world.fill is None else float(world.fill)
    values["smoothing"] = None if world.smoothing is None else int(world.smoothing)
    return values


def _check_splits(worlds: Sequence[World], splits: Mapping[int, str] | None) -> dict[int, str]:
    """Splits keyed by world id, each train or test, for worlds of the list only."""
    ids = [int(world.world_id) for world in worlds]
    if len(set(ids)) != len(ids):
        raise UsageError("world set lists a world id more than once")
    chosen = {int(world_id): split for world_id, split in (splits or {}).items()}
    stray = sorted(set(chosen) - set(ids))
    bad = sorted({split for split in chosen.values()} - set(SPLITS))
    if stray or bad:
        raise UsageError(f"world splits: unknown world ids {stray}, splits {bad} (allowed: {SPLITS})")
    return chosen


def _set_size(conn: Connection, name: str) -> int:
    """Number of worlds stored under `name`."""
    return int(conn.execute(select(func.count()).select_from(_W).where(_W.c.set_name == name)).scalar_one())


def save_world_set(
    engine: Engine,
    name: str,
    worlds: Sequence[World],
    splits: Mapping[int, str] | None = None,
    replace: bool = False,
) -> int:
    """Store `worlds` as set `name` in ONE transaction (all or nothing); returns the number stored.

    The stored worlds take `name` as their set name. `splits` maps world id -> "train" | "test" (others get
    no split). Raises UsageError if the set exists and not `replace`, or for a malformed world, in which
    case the store is left exactly as it was (a replaced set included).
    """
    if not name or ":" in name or len(name) > 64:
        raise UsageError(f"world set name {name!r} must be 1 to 64 characters without ':'")
    chosen = _check_splits(worlds, splits)
    with write_scope(engine) as conn:
        if _set_size(conn, name) and not replace:
            raise UsageError(f"world set {name!r} already exists: pass replace to overwrite it")
        conn.execute(delete(_W).where(_W.c.set_name == name))
        # Conversion happens inside the transaction: a bad world after the delete rolls the delete back too.
        rows = [_world_values(world, name, chosen.get(int(world.world_id))) for world in worlds]
        if rows:
            conn.execute(_W.insert(), rows)
    return len(rows)


def _world(row: Any) -> World:
    """A stored row back as a World (arrays copied out of the blobs, path widened to int64)."""
    shape = (row.rows, row.cols)
    metrics = np.array([np.nan if row._mapping[m] is None else row._mapping[m] for m in METRIC_NAMES])
    return World(
        set_name=row.set_name,
        world_id=int(row.world_id),
        grid=np.frombuffer(row.grid, dtype=np.uint8).reshape(shape).copy(),
        cspace=np.frombuffer(row.cspace, dtype=np.uint8).reshape(shape).copy(),
        path=np.frombuffer(row.path, dtype=np.int16).reshape(-1, 2).astype(np.int64),
        metrics=metrics,
        fill=row.fill,
        smoothing=row.smoothing,
    )


def load_world_set(engine: Engine, name: str, split: str | None = None) -> list[World]:
    """The worlds of set `name` (only those of `split` when given), by world id; UsageError if unknown."""
    query = select(_W).where(_W.c.set_name == name).order_by(_W.c.world_id)
    if split is not None:
        query = query.where(_W.c.split == split)
    with engine.connect() as conn:
        rows = conn.execute(query).all()
        if not rows and not _set_size(conn, name):
            raise _missing_set(conn, name)
    return [_world(row) for row in rows]


def _names(conn: Connection) -> list[str]:
    """Names of the stored world sets, for error messages."""
    return list(conn.execute(select(_W.c.set_name).distinct().order_by(_W.c.set_name)).scalars())


def _missing_set(conn: Connection, name: str) -> UsageError:
    """The error for a set the store lacks: what it has, and the command that imports one."""
    stored = ", ".join(_names(conn)) or "none"
    return UsageError(f"world set {name!r} is not in the store (stored sets: {stored}; 'own' is built in): import "
                      f"it with `cbfsac worlds import-barn DIR --name {name}`, DIR a BARN folder with grid_files/ "
                      "and path_files/")


def world_sets(engine: Engine) -> list[tuple[str, int]]:
    """(set name, number of worlds) of every stored set, by name."""
    query = select(_W.c.set_name, func.count()).group_by(_W.c.set_name).order_by(_W.c.set_name)
    with engine.connect() as conn:
        return [(name, int(count)) for name, count in conn.execute(query)]


def world_splits(engine: Engine, name: str) -> dict[int, str | None]:
    """World id -> split ("train", "test" or None) of set `name`; UsageError if unknown."""
    query = select(_W.c.world_id, _W.c.split).where(_W.c.set_name == name).order_by(_W.c.world_id)
    with engine.connect() as conn:
        rows = conn.execute(query).all()
        if not rows:
            raise _missing_set(conn, name)
    return {int(world_id): split for world_id, split in rows}


def delete_world_set(engine: Engine, name: str) -> int:
    """Remove set `name`; returns how many worlds went (0 when it did not exist)."""
    with write_scope(engine) as conn:
        return int(conn.execute(delete(_W).where(_W.c.set_name == name)).rowcount)
