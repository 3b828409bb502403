"""Episodes: one transaction writes the episode row, its replay tuples and its per-step trace.

A process killed at any point therefore leaves whole episodes or nothing: no tuple without its episode,
no finished episode missing tuples (`episodes.n_transitions` always equals what was recorded with it).
"""

from __future__ import annotations

import io
import math
from collections.abc import Iterable, Mapping, Sequence
from datetime import UTC, datetime
from typing import Any, NamedTuple

import numpy as np
import pandas as pd
from sqlalchemy import Connection, Engine, select
from sqlalchemy.exc import IntegrityError

from cbfsac_cli.errors import UsageError
from cbfsac_cli.modes import CBF_MODES, CONTROLLERS, OUTCOMES, TRANSITION_PARTS
from cbfsac_cli.store._json import jsonable
from cbfsac_cli.store.engine import read_scope, retrying, write_once
from cbfsac_cli.store.models import Episode, EpisodeTrace, Run
from cbfsac_cli.store.replay import insert_rows, transition_rows

_E = Episode.__table__
_TR = EpisodeTrace.__table__
_RUNS = Run.__table__

_REQUIRED = ("world_set", "world_id", "controller", "cbf_mode", "outcome")
_INT_FIELDS = ("world_id", "seed", "trial", "policy_version", "steps", "interventions", "infeasible")
_REAL_FIELDS = ("sim_time", "path_length", "min_clearance", "barn_score", "wall_time")
_REAL_FIELDS += ("solve_ms_median", "solve_ms_p99", "solve_ms_max")
_TEXT_FIELDS = ("world_set", "controller", "cbf_mode", "robot", "outcome")
#: The values a text column may hold (modes.py names them; a trace may hold any 1-D arrays, modes.TRACE_FIELDS
#: are those the episode loop keeps).
_CHOICES = {"controller": CONTROLLERS, "cbf_mode": CBF_MODES, "outcome": OUTCOMES}


class EpisodeKey(NamedTuple):
    """What identifies an episode inside one run, for resuming: the same key is not run twice. The robot is part
    of it: the Table-I matrix runs the same controller, mode, world and trial on two robot profiles."""

    world_set: str
    world_id: int
    controller: str
    cbf_mode: str
    robot: str | None
    trial: int


def _real(value: Any) -> float | None:
    """A float, None for missing or NaN (unknown)."""
    if value is None:
        return None
    number = float(value)
    return None if math.isnan(number) else number


def episode_values(meta: Mapping[str, Any]) -> dict[str, Any]:
    """Validated column values of an episode from `meta`; raises ValueError naming the bad key.

    Required: world_set, world_id, controller, cbf_mode, outcome. Optional: robot, seed, trial (default 0),
    policy_version, steps, sim_time [s], path_length [m], min_clearance [m], barn_score, interventions,
    infeasible, solve_ms_median/p99/max [ms], wall_time [s], extra (JSON-able dict).
    """
    known = set(_INT_FIELDS + _REAL_FIELDS + _TEXT_FIELDS) | {"extra"}
    unknown = sorted(set(meta) - known)
    missing = [key for key in _REQUIRED if meta.get(key) is None]
    if unknown or missing:
        raise ValueError(f"episode meta: unknown keys {unknown}, missing keys {missing}")
    for key, allowed in _CHOICES.items():
        if meta[key] not in allowed:
            raise ValueError(f"episode meta: {key} must be one of {allowed}, got {meta[key]!r}")
    values: dict[str, Any] = {key: None if meta.get(key) is None else int(meta[key]) for key in _INT_FIELDS}
    values |= {key: _real(meta.get(key)) for key in _REAL_FIELDS}
    values |= {key: None if meta.get(key) is None else str(meta[key]) for key in _TEXT_FIELDS}
    values["trial"] = values["trial"] or 0
    values["extra"] = None if meta.get("extra") is None else jsonable(dict(meta["extra"]))
    return values


def _transition_parts(transitions: Mapping[str, np.ndarray] | Sequence[np.ndarray]) -> list[np.ndarray | None]:
    """The six arrays (s, a, r, s_next, done, truncated) from a mapping or a 6-sequence, then the unit actions
    (a mapping's optional "action", else None)."""
    if isinstance(transitions, Mapping):
        return [*(transitions[key] for key in TRANSITION_PARTS), transitions.get("action")]
    parts = list(transitions)
    if len(parts) != len(TRANSITION_PARTS):
        raise ValueError(f"transitions must hold {TRANSITION_PARTS}, got {len(parts)} arrays")
    return [*parts, None]


def encode_trace(trace: Mapping[str, np.ndarray]) -> bytes:
    """The trace as .npz bytes (compressed, no pickles); every value must be a numeric 1-D array."""
    arrays = {str(key): np.asarray(value) for key, value in trace.items()}
    for key, array in arrays.items():
        if array.ndim != 1 or array.dtype.kind not in "biuf":
            raise ValueError(f"trace {key!r} must be a numeric 1-D array, got {array.dtype} {array.shape}")
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **arrays)
    return buffer.getvalue()


def decode_trace(blob: bytes) -> dict[str, np.ndarray]:
    """Inverse of `encode_trace`."""
    with np.load(io.BytesIO(blob), allow_pickle=False) as archive:
        return {key: archive[key] for key in archive.files}


def record_episode(
    engine: Engine,
    run_id: int,
    meta: Mapping[str, Any],
    transitions: Mapping[str, np.ndarray] | Sequence[np.ndarray] | None = None,
    trace: Mapping[str, np.ndarray] | None = None,
) -> int:
    """Write one finished episode, its T tuples (steps 0..T-1) and its trace in ONE transaction; its id.

    `transitions`: s (T, 9), a (T,), r (T,), s_next (T, 9), done (T,), truncated (T,), as a mapping with
    those keys (and optionally "action" (T,), the actor's unit actions) or a sequence in that order (see
    TRANSITION_PARTS). Everything is validated (ValueError)
    before the transaction starts, so a bad array never holds the write lock.
    """
    values = episode_values(meta)
    rows = [] if transitions is None else transition_rows(*_transition_parts(transitions))
    blob = None if trace is None else encode_trace(trace)
    values |= {"run_id": int(run_id), "n_transitions": len(rows), "created_at": datetime.now(UTC)}
    def write(conn: Connection, retried: bool) -> int:
        if conn.execute(select(_RUNS.c.id).where(_RUNS.c.id == run_id)).first() is None:
            raise UsageError(f"run {run_id} does not exist: start it with start_run")
        if retried:  # the connection was lost: the last attempt may have committed before it went
            written = conn.execute(select(_E.c.id).where(*_identity(values))).first()
            if written is not None:
                return int(written[0])
        try:
            episode_id = int(conn.execute(_E.insert().values(**values)).inserted_primary_key[0])
        except IntegrityError:
            raise UsageError(f"run {run_id} already holds the episode {values.get('world_set')}:"
                             f"{values.get('world_id')} {values.get('controller')}/{values.get('cbf_mode')} "
                             f"trial {values.get('trial')}: another process is writing this run") from None
        insert_rows(conn, episode_id, 0, rows)
        if blob is not None:
            conn.execute(_TR.insert().values(episode_id=episode_id, data=blob))
        return episode_id

    return write_once(engine, write)


#: The columns that name an episode inside its run (models.Episode's unique key): the run and EpisodeKey's fields.
_IDENTITY = ("run_id", *EpisodeKey._fields)


def _identity(values: Mapping[str, Any]) -> list[Any]:
    """WHERE clauses matching the episode `values` names (a NULL robot matches NULL)."""
    return [_E.c[name].is_(None) if values.get(name) is None else _E.c[name] == values[name] for name in _IDENTITY]


@retrying
def load_trace(engine: Engine, episode_id: int) -> dict[str, np.ndarray]:
    """The per-step trace arrays of an episode; raises UsageError when it has none."""
    with engine.connect() as conn:
        blob = conn.execute(select(_TR.c.data).where(_TR.c.episode_id == episode_id)).scalar_one_or_none()
    if blob is None:
        raise UsageError(f"episode {episode_id} has no trace in the store")
    return decode_trace(blob)


@retrying
def episodes_frame(engine: Engine, run_ids: Iterable[int] | None = None) -> pd.DataFrame:
    """Every episode (of `run_ids`) as one row per episode, all columns of `episodes`, ordered by id."""
    query = select(_E).order_by(_E.c.id)
    if run_ids is not None:
        query = query.where(_E.c.run_id.in_([int(run_id) for run_id in run_ids]))
    with read_scope(engine) as conn:
        rows = [dict(row._mapping) for row in conn.execute(query)]
    return pd.DataFrame(rows, columns=[column.name for column in _E.c])


@retrying
def finished_keys(engine: Engine, run_id: int) -> set[EpisodeKey]:
    """Keys of the episodes a run already recorded; a resumed run skips them."""
    columns = [_E.c[name] for name in EpisodeKey._fields]
    with engine.connect() as conn:
        rows = conn.execute(select(*columns).where(_E.c.run_id == run_id)).all()
    return {EpisodeKey(*row) for row in rows}


@retrying
def stored_meta(engine: Engine, run_id: int, key: EpisodeKey | tuple[Any, ...]) -> dict[str, Any] | None:
    """The stored row of run `run_id`'s episode `key` (EpisodeKey fields) as an episode's meta, None when the run
    has not recorded it: what a retried Ray task returns when its first attempt recorded the episode."""
    values = {"run_id": run_id, **dict(zip(EpisodeKey._fields, key, strict=True))}
    with read_scope(engine) as conn:
        row = conn.execute(select(_E).where(*_identity(values))).first()
    if row is None:
        return None
    return {k: v for k, v in row._mapping.items() if k not in ("id", "run_id", "created_at", "n_transitions")}


@retrying
def collection_sources(engine: Engine, episode_ids: Iterable[int]
                       ) -> tuple[dict[int, tuple[int | None, int]], dict[int, dict[str, Any]]]:
    """What episodes were collected with: ({episode id: (policy_version, None for random actions; run id)},
    {run id: the run's stored config}), in one snapshot."""
    wanted = sorted({int(i) for i in episode_ids})
    sources: dict[int, tuple[int | None, int]] = {}
    with read_scope(engine) as conn:
        for k in range(0, len(wanted), 500):  # under SQLite's historical 999 bound parameters
            query = select(_E.c.id, _E.c.policy_version, _E.c.run_id).where(_E.c.id.in_(wanted[k:k + 500]))
            sources.update({int(i): (None if v is None else int(v), int(run)) for i, v, run in conn.execute(query)})
        runs = sorted({run for _, run in sources.values()})
        configs = {int(i): config or {} for i, config in
                   conn.execute(select(_RUNS.c.id, _RUNS.c.config).where(_RUNS.c.id.in_(runs)))} if runs else {}
    return sources, configs
