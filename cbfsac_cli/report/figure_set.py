"""The report's figures: each drawn from the gathered data (report.figures draws the PNGs), kept with its title
and caption in a FigureSet for the page, or a note saying why it could not be drawn.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from sqlalchemy import Engine

from cbfsac_cli.report import figures, tables
from cbfsac_cli.report.gather import (
    Geometries,
    default_r_v,
    first_trace,
    run_alpha_bounds,
    run_of,
    run_r_v,
    sample_traces,
)
from cbfsac_cli.report.notes import common_worlds_text, several_per_world, time_span
from cbfsac_cli.report.render import FigureBlock
from cbfsac_cli.store import RunInfo

#: What the per-cycle solve_ms of each controller times (its tick label in the timing figure).
_SOLVERS: dict[str, str] = {"pd": "ZCBF-QP filter", "mpc": "MPC", "dwa": "DWA search"}


@dataclass
class FigureSet:
    """Figures made so far, and the notes explaining those that could not be made."""

    directory: Path
    paths: dict[str, Path] = field(default_factory=dict)
    blocks: dict[str, list[FigureBlock]] = field(default_factory=dict)

    def add(self, section: str, key: str, path: Path, title: str, caption: str) -> None:
        self.paths[key] = path
        self.blocks.setdefault(section, []).append(FigureBlock(title, path, caption))


def _episode_title(row: pd.Series, what: str) -> str:
    """A short figure title naming the episode."""
    return (f"{what}: {row['label']}, world {row['world_set']}:{row['world_id']}, trial {row['trial']}, "
            f"{row['outcome']} (episode {row['id']})")


def _episode_row(frame: pd.DataFrame, episode_id: int) -> pd.Series:
    """The episodes-frame row of `episode_id`."""
    return frame.loc[frame["id"] == episode_id].iloc[0]


def diff_figure(diffs: pd.DataFrame, common: pd.DataFrame, figs: FigureSet, notes: list[str]) -> str | None:
    """Fig. 4(e) when SAC and const rows share worlds and differ somewhere; otherwise the sentence saying why
    there is none (added to `notes` when a row is missing; the page prints it once, in the figure's section
    when it is not a note)."""
    if common.empty:
        why = "Fig. 4(e) needs a SAC row and a const-alpha row of the same controller on the same worlds"
        notes.append(why)
        return why
    if diffs.empty:
        return (f"SAC and constant alpha succeed equally often in every one of the {common_worlds_text(common)} "
                "both rows visited: there is no difference to draw")
    else:
        path = figures.success_diff_png(diffs, figs.directory / "success_diff.png")
        pairs = "controller-world pairs" if several_per_world(common) else "worlds"
        caption = (f"{len(diffs)} of {len(common)} {pairs} differ; positive bars: SAC succeeded more often than "
                   "constant alpha.")
        figs.add("diff", "success_diff", path, "Fig. 4(e): success rate, SAC minus constant alpha", caption)
        return None


def _alpha_h_figure(row: pd.Series, trace: dict[str, np.ndarray], runs: Sequence[RunInfo], figs: FigureSet) -> None:
    """Fig. 3(e)/4(f) of one episode, with r_v and the alpha bounds taken from the config of the run that
    recorded it."""
    run = run_of(row, runs)
    r_v = default_r_v() if run is None else run_r_v(run)
    bounds = run_alpha_bounds(run, str(row["controller"]))
    events = tables.trace_events(trace["t"], trace["d_o"], r_v)
    path = figures.alpha_h_png(trace, events, r_v, _episode_title(row, "alpha and h"), figs.directory / "alpha_h.png",
                               bounds)
    gaps = ", ".join(time_span(a, b) for a, b in events.gaps) or "none"
    limits = "" if bounds is None else f" Dotted lines: the alpha bounds [{bounds[0]:g}, {bounds[1]:g}] 1/s."
    caption = (f"Closest approach d_o = {events.closest_d:.3f} m at t = {events.closest_t:.1f} s; narrow gaps "
               f"(d_o < r_v + 0.1 m, r_v = {r_v:.3f} m): {gaps}.{limits}")
    figs.add("episode", "alpha_h", path, "Fig. 3(e)/4(f): alpha(t) and h(t)", caption)


def _trajectory_figures(shown: Sequence[tuple[pd.Series, dict[str, np.ndarray], str]], runs: Sequence[RunInfo],
                        geometries: Geometries, figs: FigureSet) -> None:
    """One trajectory plot per (row, trace, key), all on one alpha colour scale so they compare: the span of
    the alphas drawn and of their controllers' alpha bounds (a constant alpha then sits inside the bounds)."""
    values = [np.asarray(trace["alpha"], dtype=float) for _, trace, _ in shown]
    for row, _, _ in shown:
        bounds = run_alpha_bounds(run_of(row, runs), str(row["controller"]))
        values.append(np.asarray(bounds if bounds is not None else [], dtype=float))
    alphas = np.concatenate(values)
    alphas = alphas[np.isfinite(alphas)]
    alpha_range = (float(alphas.min()), float(alphas.max())) if alphas.size else None
    scale = " (one colour scale for both plots)" if len(shown) > 1 else ""
    for row, trace, key in shown:
        geometry = geometries.get(str(row["world_set"]), int(row["world_id"]))
        path = figures.trajectory_png(trace, geometry, _episode_title(row, "path"), figs.directory / f"{key}.png",
                                      alpha_range)
        figs.add("episode", key, path, f"Trajectory: {row['label']}",
                 f"Path coloured by alpha{scale}; a constant alpha is marked on the colour bar; light red: cells "
                 "the LiDAR saw occupied, grey: never seen, dark discs: the true obstacles.")


def episode_figures(engine: Engine, frame: pd.DataFrame, runs: Sequence[RunInfo], geometries: Geometries,
                    figs: FigureSet, notes: list[str]) -> None:
    """Fig. 3(e)/4(f) and the trajectory plots of the representative episode (and its const twin)."""
    found = first_trace(engine, tables.representative_candidates(frame))
    if found is None:
        notes.append("no SAC or const-alpha episode with a stored trace: alpha(t), h(t) and trajectories not drawn")
        return
    row = _episode_row(frame, found[0])
    _alpha_h_figure(row, found[1], runs, figs)
    shown = [(row, found[1], "trajectory")]
    if row["cbf_mode"] != "sac":
        notes.append("no SAC episode with a stored trace: the example episode is a const-alpha one")
    else:
        twin = first_trace(engine, tables.companion_candidates(frame, found[0]))
        if twin is None:
            notes.append(f"no const-alpha episode with a trace on world {row['world_set']}:{row['world_id']} "
                         "to compare with")
        else:
            shown.append((_episode_row(frame, twin[0]), twin[1], "trajectory_const"))
    _trajectory_figures(shown, runs, geometries, figs)


def timing_figure(engine: Engine, frame: pd.DataFrame, limit: int, rng: np.random.Generator,
                  figs: FigureSet) -> pd.DataFrame:
    """The solve-time / wall-time figure; returns the per-cycle solve-time table."""
    samples, read = sample_traces(engine, frame, limit, rng)
    walls = {label: pd.to_numeric(group["wall_time"], errors="coerce").to_numpy(dtype=float)
             for label, group in tables.normalise(frame).groupby("label", sort=False)}
    table = tables.table_one(frame)
    solver = {label: f"{label}\n({_SOLVERS.get(c, c)})" for label, c in zip(table["label"], table["controller"],
                                                                            strict=True)}
    path = figures.timings_png({solver[k]: samples[k] for k in table["label"] if k in samples},
                               {k: walls[k] for k in table["label"]}, figs.directory / "timings.png")
    figs.add("timing", "timings", path, "Solve time per control cycle and wall time per episode",
             f"Per-cycle solve_ms from {read} sampled traces: the ZCBF-QP filter for PD rows, the MPC for MPC rows, "
             "the DWA search for DWA; wall time per episode from every episode.")
    return tables.solve_times(samples)


def sweep_figure(sweep: pd.DataFrame, references: pd.DataFrame, figs: FigureSet) -> None:
    """The alpha-sweep figure, when a sweep is in the report."""
    if sweep.empty:
        return
    path = figures.alpha_sweep_png(sweep, references, figs.directory / "alpha_sweep.png")
    # The rows the figure draws: of a (controller, robot) the sweep has (not MPC SAC (spot) beside a Jackal sweep).
    swept = set(sweep[["controller", "robot"]].itertuples(index=False, name=None))
    shown = references[[key in swept for key in references[["controller", "robot"]].itertuples(index=False, name=None)]]
    marks = ", ".join(f"{label} (success {rate:.2f})" for label, rate in zip(shown["label"], shown["success_rate"],
                                                                            strict=True))
    caption = ("Constant-alpha ZCBF on the same worlds and seeds at each alpha; error bars: 95% Wilson intervals. "
               + (f"Horizontal lines (band: 95% Wilson): {marks}." if marks
                  else "No SAC or schedule row of the same controller to compare with."))
    figs.add("sweep", "alpha_sweep", path, "Alpha sweep: collisions versus deadlock over constant alpha", caption)
    frontier = figures.frontier_png(sweep, references, figs.directory / "frontier.png")
    figs.add("sweep", "frontier", frontier, "The frontier: what a constant alpha trades, and what adapting it buys",
             "Left: each constant alpha (label) as time to goal on successes against failure rate; stars: the "
             "schedule and SAC rows of the same controller. Right: the BARN score against alpha, those rows as "
             "lines. Error bars and bands: 95 % intervals over worlds (world-clustered bootstrap).")
