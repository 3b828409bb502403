"""`cbfsac report` without the CLI: store -> tables -> figures -> report.html / report.md / CSV files.

Reads eval runs only (never writes to the store). Works on a store holding any subset of the Table I rows and
says in the report what is missing and which command would fill it.
"""

from __future__ import annotations

import json
import math
import tempfile
from collections.abc import Callable, Sequence
from contextlib import ExitStack
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pandas as pd
from sqlalchemy import Engine

from cbfsac_cli import __version__
from cbfsac_cli.errors import CbfsacError, UsageError
from cbfsac_cli.geometry import barn
from cbfsac_cli.geometry.world import World, WorldGeometry
from cbfsac_cli.report import figures, render, tables
from cbfsac_cli.report.render import Document, FigureBlock, Section, TableBlock
from cbfsac_cli.store import RunInfo, episodes_frame, list_runs, load_trace

#: Values of --format.
FORMATS: tuple[str, ...] = ("html", "md", "all")
#: Most traces read for the solve-time figure: enough for stable quantiles, fast on a 2-core machine.
TRACE_SAMPLE: int = 200
#: r_v [m] when a run's config does not carry robot.r_v (the Jackal's circumscribing radius).
DEFAULT_R_V: float = 0.333
#: Most candidate episodes tried when looking for one with a stored trace.
_TRACE_TRIES: int = 50

#: What the per-cycle solve_ms of each controller times (its tick label in the timing figure).
_SOLVERS: dict[str, str] = {"pd": "ZCBF-QP filter", "mpc": "MPC", "dwa": "DWA search"}

WorldLoader = Callable[[str], Sequence[World]]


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
    sweep: pd.DataFrame = field(default_factory=lambda: pd.DataFrame(columns=tables.SWEEP_COLUMNS))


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


def run_r_v(run: RunInfo) -> float:
    """r_v [m] from a run's resolved config (robot.r_v), DEFAULT_R_V when absent or unreadable."""
    robot = run.config.get("robot") if isinstance(run.config, dict) else None
    value = robot.get("r_v") if isinstance(robot, dict) else None
    try:
        return DEFAULT_R_V if value is None else float(value)
    except (TypeError, ValueError):
        return DEFAULT_R_V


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


def _run_of(row: pd.Series, runs: Sequence[RunInfo]) -> RunInfo | None:
    """The run that recorded the episode `row`."""
    return next((r for r in runs if r.id == int(row["run_id"])), None)


def _default_world_loader(engine: Engine) -> WorldLoader:
    """World sets the way every command loads them (own set from package data, others from the store)."""
    # Imported here: runtime sits above report in the layering; only this default reaches up to it.
    from cbfsac_cli.runtime.worlds import load_set

    return lambda set_name: load_set(set_name, engine)


class _Geometries:
    """World geometry by (set, id), loading each set once; None (and a note) when a set cannot be loaded."""

    def __init__(self, loader: WorldLoader, notes: list[str]) -> None:
        self._loader, self._notes = loader, notes
        self._sets: dict[str, dict[int, World] | None] = {}

    def get(self, world_set: str, world_id: int) -> WorldGeometry | None:
        if world_set not in self._sets:
            try:
                self._sets[world_set] = {w.world_id: w for w in self._loader(world_set)}
            except (CbfsacError, OSError, KeyError, ValueError) as exc:
                self._notes.append(f"world set {world_set!r} could not be loaded ({exc}): true obstacles not drawn")
                self._sets[world_set] = None
        worlds = self._sets[world_set]
        world = None if worlds is None else worlds.get(int(world_id))
        return None if world is None else barn.world_geometry(world.grid)


def _first_trace(engine: Engine, candidates: Sequence[int]) -> tuple[int, dict[str, np.ndarray]] | None:
    """The first candidate episode that has a stored trace, with it."""
    for episode_id in candidates[:_TRACE_TRIES]:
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


#: Rows with fewer episodes than this are marked as too few to compare with the paper: at N = 50 (one episode
#: per test world) the 95% Wilson interval of a 0.8 success rate is already +-0.11 wide, at N = 3 it is [0.44, 1].
FEW_EPISODES: int = 50
#: What the Table I display says beside the interval of a row with fewer than FEW_EPISODES episodes.
FEW_MARK: str = "few episodes"
#: What the BARN score is, for the reader of Table I (geometry.barn.barn_score).
BARN_SCORE_NOTE: str = (
    "BARN score: success x OT / clip(T, 2 OT, 8 OT) per episode (T the time to goal, OT the time BARN's reference "
    "path takes at 2 m/s), averaged per world first, then across worlds: 0 for a failure, 0.125 to 0.5 for a "
    "success, so its maximum is 0.5 (every episode a success within 2 OT), not 1. \"BARN 4 OT\" is the 2022-2023 "
    "Challenge's score, clip(T, 4 OT, 8 OT), at most 0.25: the metric of the organisers' published baselines "
    "(their DWA: 0.16-0.17).")


def few_rows(table: pd.DataFrame) -> pd.DataFrame:
    """The Table I rows with fewer than FEW_EPISODES episodes."""
    return table[table["episodes"] < FEW_EPISODES]


def _how_many_few(table: pd.DataFrame) -> str:
    """"All 4" or "1 of 4": how many Table I rows have few episodes."""
    count = len(few_rows(table))
    return f"All {count}" if count == len(table) else f"{count} of {len(table)}"


def few_note(table: pd.DataFrame) -> str | None:
    """One sentence on the rows with few episodes (None when there are none)."""
    few = few_rows(table)
    if few.empty:
        return None
    rows = ", ".join(f"{label} N = {n}" for label, n in zip(few["label"], few["episodes"], strict=True))
    return (f"{_how_many_few(table)} rows have fewer than {FEW_EPISODES} episodes ({rows}; marked "
            f"\"{FEW_MARK}\"): their success rate is uncertain by as much as its 95% Wilson interval shows, "
            "so it is no measurement to set beside the paper's figure; more worlds or trials "
            "(e.g. --worlds test --trials 5) narrow it.")


def _table_one_display(table: pd.DataFrame) -> pd.DataFrame:
    """Table I for people: rates with 3 decimals, the Wilson interval as one cell with the few-episode mark
    beside it, the paper's figure beside."""
    pct = render.format_cell
    bounds = zip(table["ci_low"], table["ci_high"], strict=True)
    return pd.DataFrame({
        "Row": table["label"], "Episodes": table["episodes"], "Worlds": table["worlds"],
        "Success": [pct(v) for v in table["success_rate"]],
        "95% CI (Wilson)": [f"[{pct(lo)}, {pct(hi)}]" for lo, hi in bounds],
        "Sample": [FEW_MARK if n < FEW_EPISODES else "" for n in table["episodes"]],
        "Collision": [pct(v) for v in table["collision_rate"]], "Timeout": [pct(v) for v in table["timeout_rate"]],
        "BARN (max 0.5)": [pct(v) for v in table["mean_barn_score"]],
        "BARN 4 OT (max 0.25)": [pct(v) for v in table["mean_barn_score_4ot"]],
        "Paper": [pct(v) for v in table["paper_success_rate"]], "Runs": table["runs"],
    })


def _controller_name(controller: str, robot: str) -> str:
    """"MPC", or "MPC (spot)" off the Jackal."""
    return controller.upper() if robot == tables.DEFAULT_ROBOT else f"{controller.upper()} ({robot})"


def _world_names(frame: pd.DataFrame) -> list[str]:
    """"own:7" per row."""
    return [f"{s}:{w}" for s, w in zip(frame["world_set"], frame["world_id"], strict=True)]


def _per_world_display(worlds: pd.DataFrame) -> pd.DataFrame:
    """The per-world table for people: the row label stands for controller, mode and robot; units in headers."""
    return pd.DataFrame({
        "Row": worlds["label"], "World": _world_names(worlds), "Episodes": worlds["episodes"],
        "Successes": worlds["successes"], "Success": worlds["success_rate"], "Collision": worlds["collision_rate"],
        "Timeout": worlds["timeout_rate"], "BARN score": worlds["mean_barn_score"],
        "BARN 4 OT": worlds["mean_barn_score_4ot"],
        "Min clearance [m]": worlds["min_clearance"],
    })


def _diff_display(diffs: pd.DataFrame) -> pd.DataFrame:
    """The Fig. 4(e) table for people."""
    return pd.DataFrame({
        "Controller": [_controller_name(c, r) for c, r in zip(diffs["controller"], diffs["robot"], strict=True)],
        "World": _world_names(diffs), "SAC episodes": diffs["sac_episodes"],
        "Const episodes": diffs["const_episodes"], "SAC success": diffs["sac_success_rate"],
        "Const success": diffs["const_success_rate"], "SAC - const": diffs["difference"],
    })


#: Display headers (with units) of the timing tables' columns.
_WALL_HEADERS: dict[str, str] = {
    "label": "Row", "episodes": "Episodes", "wall_s_mean": "Mean [s]", "wall_s_median": "Median [s]",
    "wall_s_p95": "p95 [s]", "wall_s_max": "Max [s]", "solve_ms_median_of_medians": "Solve time [ms]",
}
_SOLVE_HEADERS: dict[str, str] = {
    "label": "Row", "cycles": "Cycles", "solve_ms_median": "Median [ms]", "solve_ms_p90": "p90 [ms]",
    "solve_ms_p99": "p99 [ms]", "solve_ms_max": "Max [ms]",
}


def _headed(frame: pd.DataFrame, headers: dict[str, str]) -> pd.DataFrame:
    """`frame` with its columns renamed for people (the CSVs keep the raw names)."""
    return frame.rename(columns=headers)


def missing_notes(table: pd.DataFrame) -> list[str]:
    """A sentence per missing Table I row with the command that would fill it; SAC rows are named first."""
    hints = tables.missing_rows(table)
    notes = []
    if not (table["cbf_mode"] == "sac").any():
        sac = [command for label, command in hints if "SAC" in label and "(" not in label]
        notes.append(f"no SAC rows: run {sac[0]}" if sac else "no SAC rows")
    notes += [f"missing row {label}: run {command}" for label, command in hints]
    return notes


def sweep_alphas(runs: Sequence[RunInfo]) -> dict[int, float]:
    """Eval run id -> its constant alpha, for the runs `cbfsac sweep` marked as part of a sweep (a `sweep` entry
    in the run's notes beside the signature); other runs, and notes that cannot be read, are left out."""
    found: dict[int, float] = {}
    for run in runs:
        try:
            notes = json.loads(run.notes or "{}")
        except json.JSONDecodeError:
            continue
        sweep = notes.get("sweep") if isinstance(notes, dict) else None
        if not isinstance(sweep, dict):
            continue
        alpha = sweep.get("alpha")
        signature = notes.get("signature")
        rows = signature.get("rows") if isinstance(signature, dict) else None
        if alpha is None and isinstance(rows, list) and len(rows) == 1 and isinstance(rows[0], dict):
            alpha = rows[0].get("alpha")  # the alpha of the run's single row
        try:
            value = float(alpha)
        except (TypeError, ValueError):
            continue
        if math.isfinite(value) and value > 0:
            found[run.id] = value
    return found


#: The command a missing alpha sweep is filled with (the protocol of the other hints: the test worlds, 5 trials).
SWEEP_HINT: str = "cbfsac sweep --controller {controller} --steps 5 --worlds test --trials 5"


def sweep_notes(sweep: pd.DataFrame, frame: pd.DataFrame) -> list[str]:
    """A sentence per ZCBF controller (of those in the report, MPC when none is) without an alpha sweep, with
    the command that makes one."""
    swept = set(sweep["controller"])
    present = [c for c in ("mpc", "pd") if (frame["controller"] == c).any()] or ["mpc"]
    if not swept:
        commands = " or ".join(SWEEP_HINT.format(controller=c) for c in present)
        return [f"alpha sweep figure missing: no sweep runs in the selected eval runs; run {commands}"]
    return [f"no {c.upper()} alpha sweep: run {SWEEP_HINT.format(controller=c)}" for c in present if c not in swept]


def _episode_title(row: pd.Series, what: str) -> str:
    """A short figure title naming the episode."""
    return (f"{what}: {row['label']}, world {row['world_set']}:{row['world_id']}, trial {row['trial']}, "
            f"{row['outcome']} (episode {row['id']})")


@dataclass
class _Figures:
    """Figures made so far, and the notes explaining those that could not be made."""

    directory: Path
    paths: dict[str, Path] = field(default_factory=dict)
    blocks: dict[str, list[FigureBlock]] = field(default_factory=dict)

    def add(self, section: str, key: str, path: Path, title: str, caption: str) -> None:
        self.paths[key] = path
        self.blocks.setdefault(section, []).append(FigureBlock(title, path, caption))


def _several_per_world(common: pd.DataFrame) -> bool:
    """Whether several controllers (or robots) share the worlds of `common` (a row per controller-world pair)."""
    return len(common) > len(common[tables.WORLD_KEY].drop_duplicates())


def common_worlds_text(common: pd.DataFrame) -> str:
    """How many worlds the SAC and const rows share: "3 worlds", or "3 worlds (6 controller-world pairs)"."""
    worlds = len(common[tables.WORLD_KEY].drop_duplicates())
    text = f"{worlds} world" + ("" if worlds == 1 else "s")
    return f"{text} ({len(common)} controller-world pairs)" if _several_per_world(common) else text


def _diff_figure(diffs: pd.DataFrame, common: pd.DataFrame, figs: _Figures, notes: list[str]) -> str | None:
    """Fig. 4(e) when SAC and const rows share worlds and differ somewhere; otherwise the sentence saying why
    there is none (also added to `notes`)."""
    if common.empty:
        why = "Fig. 4(e) needs a SAC row and a const-alpha row of the same controller on the same worlds"
    elif diffs.empty:
        why = (f"Fig. 4(e): SAC and const alpha have the same success rate on all {common_worlds_text(common)} "
               "both rows visited, so there is nothing to draw")
    else:
        path = figures.success_diff_png(diffs, figs.directory / "success_diff.png")
        pairs = "controller-world pairs" if _several_per_world(common) else "worlds"
        caption = (f"{len(diffs)} of {len(common)} {pairs} differ; positive bars: SAC succeeded more often than "
                   "constant alpha.")
        figs.add("diff", "success_diff", path, "Fig. 4(e): success rate, SAC minus constant alpha", caption)
        return None
    notes.append(why)
    return why


def _episode_row(frame: pd.DataFrame, episode_id: int) -> pd.Series:
    """The episodes-frame row of `episode_id`."""
    return frame.loc[frame["id"] == episode_id].iloc[0]


def time_span(start: float, end: float) -> str:
    """A time interval as text at 0.1 s: "2.6-13.2 s", or "4.5 s" when both ends print alike (one cycle)."""
    a, b = f"{start:.1f}", f"{end:.1f}"
    return f"{a} s" if a == b else f"{a}-{b} s"


def _alpha_h_figure(row: pd.Series, trace: dict[str, np.ndarray], runs: Sequence[RunInfo], figs: _Figures) -> None:
    """Fig. 3(e)/4(f) of one episode, with r_v and the alpha bounds taken from the config of the run that
    recorded it."""
    run = _run_of(row, runs)
    r_v = DEFAULT_R_V if run is None else run_r_v(run)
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
                        geometries: _Geometries, figs: _Figures) -> None:
    """One trajectory plot per (row, trace, key), all on one alpha colour scale so they compare: the span of
    the alphas drawn and of their controllers' alpha bounds (a constant alpha then sits inside the bounds)."""
    values = [np.asarray(trace["alpha"], dtype=float) for _, trace, _ in shown]
    for row, _, _ in shown:
        bounds = run_alpha_bounds(_run_of(row, runs), str(row["controller"]))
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


def _episode_figures(engine: Engine, frame: pd.DataFrame, runs: Sequence[RunInfo], geometries: _Geometries,
                     figs: _Figures, notes: list[str]) -> None:
    """Fig. 3(e)/4(f) and the trajectory plots of the representative episode (and its const twin)."""
    found = _first_trace(engine, tables.representative_candidates(frame))
    if found is None:
        notes.append("no SAC or const-alpha episode with a stored trace: alpha(t), h(t) and trajectories not drawn")
        return
    row = _episode_row(frame, found[0])
    _alpha_h_figure(row, found[1], runs, figs)
    shown = [(row, found[1], "trajectory")]
    if row["cbf_mode"] != "sac":
        notes.append("no SAC episode with a stored trace: the example episode is a const-alpha one")
    else:
        twin = _first_trace(engine, tables.companion_candidates(frame, found[0]))
        if twin is None:
            notes.append(f"no const-alpha episode with a trace on world {row['world_set']}:{row['world_id']} "
                         "to compare with")
        else:
            shown.append((_episode_row(frame, twin[0]), twin[1], "trajectory_const"))
    _trajectory_figures(shown, runs, geometries, figs)


def _timing_figure(engine: Engine, frame: pd.DataFrame, limit: int, rng: np.random.Generator,
                   figs: _Figures) -> pd.DataFrame:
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


def _sweep_figure(sweep: pd.DataFrame, references: pd.DataFrame, figs: _Figures) -> None:
    """The alpha-sweep figure, when a sweep is in the report."""
    if sweep.empty:
        return
    path = figures.alpha_sweep_png(sweep, references, figs.directory / "alpha_sweep.png")
    shown = references[references["controller"].isin(set(sweep["controller"]))]
    marks = ", ".join(f"{label} (success {rate:.2f})" for label, rate in zip(shown["label"], shown["success_rate"],
                                                                            strict=True))
    caption = ("Constant-alpha ZCBF on the same worlds and seeds at each alpha; error bars: 95% Wilson intervals. "
               + (f"Horizontal lines (band: 95% Wilson): {marks}." if marks
                  else "No SAC or schedule row of the same controller to compare with."))
    figs.add("sweep", "alpha_sweep", path, "Alpha sweep: collisions versus deadlock over constant alpha", caption)


#: What the alpha column of the sweep table says for the rows whose alpha varies.
_VARYING: dict[str, str] = {"sac": "SAC (adaptive)", "schedule": "schedule"}


def _sweep_display(sweep: pd.DataFrame, references: pd.DataFrame) -> pd.DataFrame:
    """The sweep table for people, each controller's SAC / schedule rows after its alphas."""
    pct = render.format_cell
    rows = []
    refs = references[references["controller"].isin(set(sweep["controller"]))]
    for (controller, robot), part in sweep.groupby(["controller", "robot"], sort=False):
        mine = refs[(refs["controller"] == controller) & (refs["robot"] == robot)]
        for r in [*part.to_dict("records"), *mine.to_dict("records")]:
            alpha = f"{r['alpha']:g}" if "alpha" in r else _VARYING.get(r["cbf_mode"], r["cbf_mode"])
            rows.append({
                "Controller": part["label"].iloc[0], "alpha": alpha, "Episodes": r["episodes"],
                "Worlds": r["worlds"], "Success": pct(r["success_rate"]),
                "95% CI (Wilson)": f"[{pct(r['ci_low'])}, {pct(r['ci_high'])}]",
                "Collision": pct(r["collision_rate"]), "Timeout": pct(r["timeout_rate"]),
                "T succ [s]": pct(r["mean_sim_time_success"], 1),
                "Infeasible / episode": pct(r["infeasible_per_episode"], 1), "Runs": r["runs"],
            })
    return pd.DataFrame(rows)


def _runs_paragraph(runs: Sequence[RunInfo], frame: pd.DataFrame) -> str:
    """Which eval runs the report used, with their commands and episode counts."""
    counts = frame.groupby("run_id").size()
    parts = [f"{r.id} ({r.status}, {int(counts.get(r.id, 0))} episodes, {r.started_at:%Y-%m-%d %H:%M} UTC: "
             f"{r.command})" for r in runs]
    return "Eval runs used: " + "; ".join(parts) + "."


def check_format(fmt: str) -> None:
    """UsageError unless `fmt` is one of FORMATS."""
    if fmt not in FORMATS:
        raise UsageError(f"--format must be one of {', '.join(FORMATS)}, got {fmt!r}")


def build_report(engine: Engine, run_ids: Sequence[int] | None = None, out: Path = Path("report"),
                 fmt: str = "all", *, trace_sample: int = TRACE_SAMPLE, seed: int = 0,
                 world_loader: WorldLoader | None = None) -> ReportResult:
    """Write the report of `run_ids` (default: every eval run) into `out` as `fmt` (html, md or all) plus
    CSVs of every table. Raises UsageError when there is no eval run or no episode to report on."""
    check_format(fmt)
    runs = resolve_runs(engine, run_ids)
    frame = episodes_frame(engine, [r.id for r in runs])
    if frame.empty:
        raise UsageError(f"eval runs {', '.join(str(r.id) for r in runs)} hold no episodes yet")
    frame = tables.normalise(frame)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    notes: list[str] = []
    # Sweep runs have their own section: pooled into Table I, their alphas would turn the const row into an
    # average over the sweep.
    run_alphas = sweep_alphas(runs)
    everything, frame = frame, frame[~frame["run_id"].astype(int).isin(list(run_alphas))]
    sweep = tables.sweep_table(everything, run_alphas)
    references = tables.reference_rows(frame)
    table1 = tables.table_one(frame)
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
        figs = _Figures(fig_dir)
        _sweep_figure(sweep, references, figs)
        no_diff = _diff_figure(diffs, common, figs, notes)
        geometries = _Geometries(world_loader or _default_world_loader(engine), notes)
        _episode_figures(engine, frame, runs, geometries, figs, notes)
        solve = _timing_figure(engine, frame, trace_sample, np.random.default_rng(seed), figs)
        csv_frames = {"table1": table1, "per_world": worlds, "success_diff": diffs, "wall_times": walls,
                      "solve_times": solve, "alpha_sweep": sweep}
        csvs = dict(zip(csv_frames, render.write_csvs(csv_frames, out), strict=True))
        doc = _document(runs, everything, table1, worlds, diffs, walls, solve, figs, notes,
                        _sweep_section(sweep, references, run_alphas, figs, missing_sweeps), no_diff)
        html_path = md_path = None
        if fmt in ("html", "all"):
            html_path = out / "report.html"
            html_path.write_text(render.render_html(doc), encoding="utf-8")
        if fmt in ("md", "all"):
            md_path = out / "report.md"
            md_path.write_text(render.render_markdown(doc, out), encoding="utf-8")
        kept = figs.paths if fmt in ("md", "all") else {}
    return ReportResult(out_dir=out, html=html_path, markdown=md_path, csvs=csvs, figures=kept, table1=table1,
                        run_ids=[r.id for r in runs], notes=notes, sweep=sweep)


def _sweep_section(sweep: pd.DataFrame, references: pd.DataFrame, run_alphas: dict[int, float],
                   figs: _Figures, missing: list[str]) -> Section:
    """The alpha sweep (the paper's Fig. 1 in numbers), or (`missing`, from sweep_notes) what would fill it."""
    title = "Alpha sweep: collisions versus deadlock"
    if sweep.empty:
        return Section(title, missing)
    ids = ", ".join(str(i) for i in sorted(run_alphas))
    paragraphs = [
        "The paper's Fig. 1 in numbers: a constant alpha either brakes early, far from obstacles, and stops short "
        "of narrow gaps (timeouts, a deadlock) or lets the robot come close before the filter acts (collisions). "
        "Each point is a constant-alpha ZCBF eval run of cbfsac sweep on the same worlds and seeds; the SAC and "
        "schedule rows of the same controller, whose alpha varies during an episode, are drawn as horizontal lines.",
        f"The sweep runs ({ids}) appear only here: Table I and the other figures leave them out.",
    ]
    return Section(title, paragraphs, [*figs.blocks.get("sweep", []),
                                       TableBlock("Alpha sweep", _sweep_display(sweep, references),
                                                  "Runs: the sweep eval runs (or, for SAC / schedule rows, the "
                                                  "eval runs) whose episodes the row pools.")])


def _document(runs: Sequence[RunInfo], frame: pd.DataFrame, table1: pd.DataFrame, worlds: pd.DataFrame,
              diffs: pd.DataFrame, walls: pd.DataFrame, solve: pd.DataFrame, figs: _Figures,
              notes: list[str], sweep: Section, no_diff: str | None = None) -> Document:
    """The report's sections, in the paper's order. `no_diff`: why Fig. 4(e) is not drawn (None: it is)."""
    now = datetime.now(UTC)
    intro = [f"Generated {now:%Y-%m-%d %H:%M} UTC by cbfsac {__version__} from {len(frame)} episodes.",
             _runs_paragraph(runs, frame)]
    pooled = table1[table1["runs"].str.contains(",")]
    if not pooled.empty:
        rows = zip(pooled["label"], pooled["runs"], strict=True)
        intro.append("Rows pooling episodes of several runs: " + "; ".join(f"{a} (runs {b})" for a, b in rows) + ".")
    few = few_note(table1)
    if few is not None:
        # Said first, before any number is read: 1.000 beside the paper's 0.71 means little at N = 3.
        intro.insert(0, f"Caution: {_how_many_few(table1)} Table I rows have fewer than {FEW_EPISODES} episodes, "
                        "too few to compare with the paper's figures (see Table I).")
    sections = [
        Section("Table I: success rate", [
            "Success, collision and timeout rates per controller and ZCBF mode; 95% Wilson interval on the success "
            "rate; the paper's success rate beside.", *([few] if few is not None else []), BARN_SCORE_NOTE,
        ], [TableBlock("Table I", _table_one_display(table1), "Runs: the eval runs whose episodes the row pools.")]),
    ]
    if notes:
        sections.append(Section("Missing or incomplete", notes))
    sections.append(sweep)
    # An empty table would show headers and no rows: say why there is none instead.
    diff_blocks = [] if diffs.empty else [TableBlock("Success difference per world", _diff_display(diffs))]
    sections.append(Section("Fig. 4(e): where SAC and constant alpha differ", [f"{no_diff}."] if no_diff else [],
                            [*figs.blocks.get("diff", []), *diff_blocks]))
    sections.append(Section("Fig. 3(e)/4(f): one episode", [], figs.blocks.get("episode", [])))
    sections.append(Section("Computation time", [], [*figs.blocks.get("timing", []),
                                                     TableBlock("Per-cycle solve time", _headed(solve, _SOLVE_HEADERS)),
                                                     TableBlock("Wall time per episode", _headed(walls, _WALL_HEADERS),
                                                                "Solve time: the median over episodes of each "
                                                                "episode's median per-cycle solve time.")]))
    sections.append(Section("Per-world results", [], [TableBlock("Per world", _per_world_display(worlds),
                                                                 "Min clearance: the least true (signed) distance "
                                                                 "between the robot's footprint and an obstacle over "
                                                                 "the world's episodes.")]))
    return Document("cbfsac report: adaptive ZCBF with SAC-tuned alpha", intro, sections)
