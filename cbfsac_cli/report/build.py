"""`cbfsac report` without the CLI: store -> tables -> figures -> report.html / report.md / CSV files.

Reads eval runs only (never writes to the store). Works on a store holding any subset of the Table I rows and
says in the report what is missing and which command would fill it. The parts: report.gather (what is read),
report.tables (the numbers), report.figure_set and report.figures (the figures), report.notes (the sentences),
report.page (the page) and report.render (HTML, markdown, CSV).
"""

from __future__ import annotations

import tempfile
from collections.abc import Sequence
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from sqlalchemy import Engine

from cbfsac_cli.errors import UsageError
from cbfsac_cli.report import render, tables
from cbfsac_cli.report.compare import against_best_constant
from cbfsac_cli.report.figure_set import FigureSet, diff_figure, episode_figures, sweep_figure, timing_figure
from cbfsac_cli.report.gather import Geometries, WorldLoader, resolve_runs, sweep_alphas
from cbfsac_cli.report.notes import FEW_EPISODES, few_rows, missing_notes, sweep_notes
from cbfsac_cli.report.page import document, sweep_section
from cbfsac_cli.store import episodes_frame

#: What callers import from here besides build_report (the CLI's Table I reads the few-episode rule).
__all__ = ["FEW_EPISODES", "FORMATS", "TRACE_SAMPLE", "ReportResult", "WorldLoader", "build_report", "check_format",
           "few_rows"]

#: Values of --format.
FORMATS: tuple[str, ...] = ("html", "md", "all")
#: Most traces read for the solve-time figure: enough for stable quantiles, fast on a 2-core machine.
TRACE_SAMPLE: int = 200
#: The CSV files a report writes (one per table).
CSV_NAMES: tuple[str, ...] = ("table1", "per_world", "success_diff", "wall_times", "solve_times", "alpha_sweep")


def clear_previous(out: Path) -> None:
    """Remove what an earlier report wrote into `out` (report.html, report.md, its CSVs, figures/*.png), so a
    report into the same folder leaves none of the last one's files beside its own; nothing else is touched."""
    for name in ("report.html", "report.md", *(f"{n}.csv" for n in CSV_NAMES)):
        (out / name).unlink(missing_ok=True)
    figures = out / "figures"
    if figures.is_dir():
        for png in figures.glob("*.png"):
            png.unlink()


@dataclass(frozen=True)
class ReportResult:
    """What `build_report` wrote: the files (None when not asked for), Table I, the runs used, the notes.

    figures: the PNGs under out/figures by key (success_diff, alpha_h, trajectory, trajectory_const, timings,
    alpha_sweep); empty for --format html, whose figures live only inside report.html.
    sweep: the alpha-sweep table (tables.SWEEP_COLUMNS), empty when no selected run is part of a sweep.
    """

    out_dir: Path
    html: Path | None
    markdown: Path | None
    csvs: dict[str, Path]
    figures: dict[str, Path]
    table1: pd.DataFrame
    run_ids: list[int]
    notes: list[str] = field(default_factory=list)
    #: The runs Table I pooled (run_ids less the sweep runs, which have their own section).
    table1_run_ids: list[int] = field(default_factory=list)
    sweep: pd.DataFrame = field(default_factory=lambda: pd.DataFrame(columns=tables.SWEEP_COLUMNS))


def check_format(fmt: str) -> None:
    """UsageError unless `fmt` is one of FORMATS."""
    if fmt not in FORMATS:
        raise UsageError(f"--format must be one of {', '.join(FORMATS)}, got {fmt!r}")


def build_report(engine: Engine, run_ids: Sequence[int] | None = None, out: Path = Path("report"),
                 fmt: str = "all", *, trace_sample: int = TRACE_SAMPLE, seed: int = 0,
                 world_loader: WorldLoader | None = None) -> ReportResult:
    """Write the report of `run_ids` (default: every eval run) into `out` as `fmt` (html, md or all) plus
    CSVs of every table. Raises UsageError when there is no eval run or no episode to report on.

    world_loader: a world set's worlds by name, for the true obstacles in the trajectory plots (the CLI passes
    runtime.worlds.load_set on the store); None: the plots show the sensed map alone."""
    check_format(fmt)
    runs = resolve_runs(engine, run_ids)
    frame = episodes_frame(engine, [r.id for r in runs])
    if frame.empty:
        raise UsageError(f"eval runs {', '.join(str(r.id) for r in runs)} hold no episodes yet")
    frame = tables.normalise(frame)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    clear_previous(out)
    notes: list[str] = []
    # Sweep runs have their own section: pooled into Table I, their alphas would turn the const row into an
    # average over the sweep.
    run_alphas = sweep_alphas(runs)
    everything, frame = frame, frame[~frame["run_id"].astype(int).isin(list(run_alphas))]
    sweep = tables.sweep_table(everything, run_alphas)
    references = tables.reference_rows(frame)
    swept = everything[everything["run_id"].astype(int).isin(list(run_alphas))]
    table1 = against_best_constant(tables.table_one(frame), frame, swept, run_alphas)
    notes += missing_notes(table1)
    worlds = tables.per_world(frame)
    common = tables.success_differences(worlds, nonzero_only=False)
    diffs = tables.success_differences(worlds)
    walls = tables.wall_times(frame)
    missing_sweeps = sweep_notes(sweep, everything)
    notes += missing_sweeps
    with ExitStack() as stack:
        # The markdown links its figures from out/figures; HTML alone embeds them, so they need no home.
        fig_dir = out / "figures" if fmt in ("md", "all") else Path(stack.enter_context(tempfile.TemporaryDirectory()))
        figs = FigureSet(fig_dir)
        sweep_figure(sweep, references, figs)
        no_diff = diff_figure(diffs, common, figs, notes)
        geometries = Geometries(world_loader, notes)
        episode_figures(engine, frame, runs, geometries, figs, notes)
        solve = timing_figure(engine, frame, trace_sample, np.random.default_rng(seed), figs)
        csv_frames = dict(zip(CSV_NAMES, (table1, worlds, diffs, walls, solve, sweep), strict=True))
        csvs = dict(zip(csv_frames, render.write_csvs(csv_frames, out), strict=True))
        doc = document(runs, everything, table1, worlds, diffs, walls, solve, figs, notes,
                       sweep_section(sweep, references, run_alphas, figs, missing_sweeps), no_diff,
                       store=engine.url.render_as_string(hide_password=True))
        html_path = md_path = None
        if fmt in ("html", "all"):
            html_path = out / "report.html"
            html_path.write_text(render.render_html(doc), encoding="utf-8")
        if fmt in ("md", "all"):
            md_path = out / "report.md"
            md_path.write_text(render.render_markdown(doc, out), encoding="utf-8")
        kept = figs.paths if fmt in ("md", "all") else {}
    return ReportResult(out_dir=out, html=html_path, markdown=md_path, csvs=csvs, figures=kept, table1=table1,
                        run_ids=[r.id for r in runs], notes=notes, sweep=sweep,
                        table1_run_ids=sorted(int(r) for r in frame["run_id"].unique()))
