"""What the report reads: the eval runs, their configs (r_v, alpha bounds, sweep alphas), traces and worlds.

Store reads only, never writes; the page is assembled in report.page, the figures in report.figure_set.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence

import numpy as np
import pandas as pd
from sqlalchemy import Engine

from cbfsac_cli.config import default_value
from cbfsac_cli.errors import CbfsacError, UsageError
from cbfsac_cli.geometry import barn
from cbfsac_cli.geometry.world import World, WorldGeometry
from cbfsac_cli.report import tables
from cbfsac_cli.store import RunInfo, list_runs, load_trace

#: Most candidate episodes tried when looking for one with a stored trace.
TRACE_TRIES: int = 50

#: World set name -> its worlds (the CLI passes runtime.worlds.load_set on the store: the report sits below
#: runtime and never imports it).
WorldLoader = Callable[[str], Sequence[World]]


def resolve_runs(engine: Engine, run_ids: Sequence[int] | None) -> list[RunInfo]:
    """The eval runs to report on: `run_ids` (each must be an eval run), else every eval run in the store."""
    runs = list_runs(engine, kind="eval")
    if not runs:
        raise UsageError("the store holds no eval runs: run `cbfsac eval --controller mpc --cbf const --worlds test`")
    if not run_ids:
        return runs
    by_id = {run.id: run for run in runs}
    unknown = sorted(set(run_ids) - set(by_id))
    if unknown:
        raise UsageError(f"--eval-run {', '.join(map(str, unknown))}: no such eval run "
                         f"(eval runs: {', '.join(str(r.id) for r in runs)})")
    return [by_id[i] for i in sorted(set(run_ids))]


def default_r_v() -> float:
    """r_v [m] of configs/default.toml (robot.r_v, the Jackal's circumscribing radius)."""
    return float(default_value("robot.r_v"))


def run_r_v(run: RunInfo) -> float:
    """r_v [m] from a run's resolved config (robot.r_v), default.toml's when absent or unreadable."""
    robot = run.config.get("robot") if isinstance(run.config, dict) else None
    value = robot.get("r_v") if isinstance(robot, dict) else None
    try:
        return default_r_v() if value is None else float(value)
    except (TypeError, ValueError):
        return default_r_v()


def run_alpha_bounds(run: RunInfo | None, controller: str) -> tuple[float, float] | None:
    """(alpha_min, alpha_max) [1/s] of `controller` from a run's resolved config (zcbf.<controller>), None when
    the run, the controller (DWA has no ZCBF) or the values are missing or unreadable."""
    zcbf = run.config.get("zcbf") if run is not None and isinstance(run.config, dict) else None
    section = zcbf.get(controller) if isinstance(zcbf, dict) else None
    if not isinstance(section, dict):
        return None
    try:
        low, high = float(section["alpha_min"]), float(section["alpha_max"])
    except (KeyError, TypeError, ValueError):
        return None
    return (low, high) if math.isfinite(low) and math.isfinite(high) and 0 < low < high else None


def run_of(row: pd.Series, runs: Sequence[RunInfo]) -> RunInfo | None:
    """The run that recorded the episode `row`."""
    return next((r for r in runs if r.id == int(row["run_id"])), None)


class Geometries:
    """World geometry by (set, id), loading each set once; None (and a note) when a set cannot be loaded, None
    (no note) without a loader."""

    def __init__(self, loader: WorldLoader | None, notes: list[str]) -> None:
        self._loader, self._notes = loader, notes
        self._sets: dict[str, dict[int, World] | None] = {}

    def get(self, world_set: str, world_id: int) -> WorldGeometry | None:
        if self._loader is None:
            return None
        if world_set not in self._sets:
            try:
                self._sets[world_set] = {w.world_id: w for w in self._loader(world_set)}
            except (CbfsacError, OSError, KeyError, ValueError) as exc:
                self._notes.append(f"world set {world_set!r} could not be loaded ({exc}): true obstacles not drawn")
                self._sets[world_set] = None
        worlds = self._sets[world_set]
        world = None if worlds is None else worlds.get(int(world_id))
        return None if world is None else barn.world_geometry(world.grid)


def first_trace(engine: Engine, candidates: Sequence[int]) -> tuple[int, dict[str, np.ndarray]] | None:
    """The first candidate episode that has a stored trace, with it."""
    for episode_id in candidates[:TRACE_TRIES]:
        try:
            return episode_id, load_trace(engine, episode_id)
        except UsageError:
            continue
    return None


def sample_traces(engine: Engine, episodes: pd.DataFrame, limit: int,
                  rng: np.random.Generator) -> tuple[dict[str, np.ndarray], int]:
    """Per-cycle solve_ms [ms] per row label from at most `limit` traces, spread evenly over the rows;
    also how many traces were read."""
    frame = tables.normalise(episodes)
    labels = list(dict.fromkeys(tables.table_one(episodes)["label"]))
    per_row = max(1, limit // max(1, len(labels)))
    samples: dict[str, np.ndarray] = {}
    read = 0
    for label in labels:
        ids = frame.loc[frame["label"] == label, "id"].to_numpy()
        chosen = rng.choice(ids, size=min(per_row, ids.size), replace=False) if ids.size else ids
        values = []
        for episode_id in sorted(int(i) for i in chosen):
            try:
                trace = load_trace(engine, episode_id)
            except UsageError:
                continue
            read += 1
            if "solve_ms" in trace:
                values.append(np.asarray(trace["solve_ms"], dtype=float))
        if values:
            samples[label] = np.concatenate(values)
    return samples, read


def sweep_alphas(runs: Sequence[RunInfo]) -> dict[int, float]:
    """Eval run id -> its constant alpha (runs.alpha), for the runs `cbfsac sweep` marked as part of a sweep (a
    `sweep` entry in the run's notes beside the signature); other runs, and notes that cannot be read, are left
    out."""
    found: dict[int, float] = {}
    for run in runs:
        try:
            notes = json.loads(run.notes or "{}")
        except json.JSONDecodeError:
            continue
        if not (isinstance(notes, dict) and isinstance(notes.get("sweep"), dict)):
            continue
        try:
            value = float(run.alpha or "nan")
        except ValueError:
            continue
        if math.isfinite(value) and value > 0:
            found[run.id] = value
    return found


def config_differences(config: dict[str, object], limit: int = 12) -> list[str]:
    """"key=value" for each leaf of a run's resolved config that differs from configs/default.toml (at most
    `limit`, then "... and N more"); keys default.toml lacks count as differences."""
    out: list[str] = []

    def walk(node: object, prefix: str) -> None:
        if isinstance(node, dict):
            for key, value in node.items():
                walk(value, f"{prefix}.{key}" if prefix else str(key))
            return
        try:
            same = default_value(prefix) == node
        except (KeyError, TypeError):
            same = False
        if not same:
            out.append(f"{prefix}={json.dumps(node)}")

    walk(config if isinstance(config, dict) else {}, "")
    return out if len(out) <= limit else [*out[:limit], f"... and {len(out) - limit} more"]


def source_commit() -> str | None:
    """The short git commit of the code making the report, None outside a git checkout (an installed wheel)."""
    import subprocess
    from pathlib import Path

    try:
        done = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=Path(__file__).resolve().parent,
                              capture_output=True, text=True, timeout=5)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=Path(__file__).resolve().parent, capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return None
    if done.returncode != 0:
        return None
    return done.stdout.strip() + (" (with uncommitted changes)" if dirty.stdout.strip() else "")
