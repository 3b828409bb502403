"""The report's page: the tables for people (units in the headers, intervals as one cell) and the sections in
the paper's order, as a render.Document (report.render writes it as HTML or markdown).
"""

from __future__ import annotations

from collections.abc import Sequence
from datetime import UTC, datetime

import pandas as pd

from cbfsac_cli import __version__
from cbfsac_cli.report import render, tables
from cbfsac_cli.report.figure_set import FigureSet
from cbfsac_cli.report.gather import config_differences, source_commit
from cbfsac_cli.report.notes import BARN_SCORE_NOTE, FEW_EPISODES, FEW_MARK, few_note, how_many_few
from cbfsac_cli.report.render import Document, Section, TableBlock
from cbfsac_cli.store import RunInfo
from cbfsac_cli.store.engine import masked_passwords


def _world_cell(table: pd.DataFrame | dict, name: str, digits: int = 3) -> list[str] | str:
    """A figure's 95 % interval over worlds as one cell ("[0.87, 0.95]"), per row of a table or for one record."""
    pct = render.format_cell
    low, high = table[f"{name}_world_low"], table[f"{name}_world_high"]
    if isinstance(table, dict):
        return f"[{pct(low, digits)}, {pct(high, digits)}]"
    return [f"[{pct(lo, digits)}, {pct(hi, digits)}]" for lo, hi in zip(low, high, strict=True)]


def _table_one_display(table: pd.DataFrame) -> pd.DataFrame:
    """Table I for people: rates with 3 decimals, each with its 95 % interval over worlds as one cell, the
    success rate's Wilson interval with the few-episode mark beside it, the paper's figure beside."""
    pct = render.format_cell
    bounds = zip(table["ci_low"], table["ci_high"], strict=True)
    return pd.DataFrame({
        "Row": table["label"], "Episodes": table["episodes"], "Worlds": table["worlds"],
        "Success": [pct(v) for v in table["success_rate"]],
        "95% over worlds": _world_cell(table, "success_rate"),
        "95% CI (Wilson)": [f"[{pct(lo)}, {pct(hi)}]" for lo, hi in bounds],
        "Sample": [FEW_MARK if n < FEW_EPISODES else "" for n in table["episodes"]],
        "Collision": [pct(v) for v in table["collision_rate"]],
        "Collision, 95% over worlds": _world_cell(table, "collision_rate"),
        "Timeout": [pct(v) for v in table["timeout_rate"]],
        "BARN (max 0.5)": [pct(v) for v in table["mean_barn_score"]],
        "BARN, 95% over worlds": _world_cell(table, "mean_barn_score"),
        "BARN 4 OT (max 0.25)": [pct(v) for v in table["mean_barn_score_4ot"]],
        "BARN vs best const (paired)": _against_best(table),
        "Paper": [pct(v) for v in table["paper_success_rate"]], "Runs": table["runs"],
    })


def _against_best(table: pd.DataFrame) -> list[str]:
    """Each row's BARN score minus its controller's best constant alpha's, paired, with its interval over worlds;
    '-' without a constant to compare with or a common pair."""
    if "best_const" not in table:
        return ["-"] * len(table)
    cells = []
    for r in table.to_dict("records"):
        if r["best_const"] is None or r["barn_vs_best"] != r["barn_vs_best"]:
            cells.append("-")
        elif r["cbf_mode"] == "const" and r["best_const"] == "const row":
            cells.append("the best constant")
        else:
            cells.append(f"{r['barn_vs_best']:+.3f} [{r['barn_vs_best_low']:+.3f}, {r['barn_vs_best_high']:+.3f}] "
                         f"vs {r['best_const']}")
    return cells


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
                "95% over worlds": _world_cell(r, "success_rate"),
                "95% CI (Wilson)": f"[{pct(r['ci_low'])}, {pct(r['ci_high'])}]",
                "Collision": pct(r["collision_rate"]), "Collision, 95% over worlds": _world_cell(r, "collision_rate"),
                "Timeout": pct(r["timeout_rate"]), "BARN": pct(r["mean_barn_score"]),
                "BARN, 95% over worlds": _world_cell(r, "mean_barn_score"),
                "T succ [s]": pct(r["mean_sim_time_success"], 1),
                "T succ, 95% over worlds": _world_cell(r, "mean_sim_time_success", 1),
                "Infeasible / episode": pct(r["infeasible_per_episode"], 1), "Runs": r["runs"],
            })
    return pd.DataFrame(rows)


def provenance(store: str, runs: Sequence[RunInfo], frame: pd.DataFrame) -> list[str]:
    """Where the report came from: the store, the code, each run's config (as it differs from the defaults)
    and the SAC policy versions its rows evaluated."""
    commit = source_commit()
    code = f"cbfsac {__version__}" + (f", commit {commit}" if commit else " (not a git checkout)")
    by_version: dict[str, list[int]] = {}
    by_config: dict[str, list[int]] = {}
    for run in runs:
        by_version.setdefault(run.version, []).append(run.id)
        changed = config_differences(run.config)
        by_config.setdefault("configs/default.toml" if not changed else "default.toml with " + ", ".join(changed),
                             []).append(run.id)

    def ids(runs_of: list[int]) -> str:
        return ("run " if len(runs_of) == 1 else "runs ") + ", ".join(map(str, runs_of))

    lines = [f"Store: {store}. Made by {code}; the runs were recorded by "
             + "; ".join(f"cbfsac {v} ({ids(r)})" for v, r in by_version.items()) + "."]
    lines.append("Configs: " + "; ".join(f"{ids(r)}: {c}" for c, r in by_config.items()) + ".")
    sac = frame[frame["cbf_mode"] == "sac"]
    if not sac.empty:
        versions = sac.groupby("label")["policy_version"].apply(lambda v: sorted({int(x) for x in v.dropna()}))
        lines.append("SAC policy versions: " + "; ".join(f"{label}: v{', v'.join(map(str, vs))}" if vs else
                                                         f"{label}: none recorded" for label, vs in versions.items())
                     + ".")
    return lines


def _runs_paragraph(runs: Sequence[RunInfo], frame: pd.DataFrame) -> str:
    """Which eval runs the report used, with their commands and episode counts."""
    counts = frame.groupby("run_id").size()
    parts = [f"{r.id} ({r.status}, {int(counts.get(r.id, 0))} episodes, {r.started_at:%Y-%m-%d %H:%M} UTC: "
             f"{masked_passwords(r.command)})" for r in runs]
    return "Eval runs used: " + "; ".join(parts) + "."


def sweep_section(sweep: pd.DataFrame, references: pd.DataFrame, run_alphas: dict[int, float],
                  figs: FigureSet, missing: list[str]) -> Section:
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


def document(runs: Sequence[RunInfo], frame: pd.DataFrame, table1: pd.DataFrame, worlds: pd.DataFrame,
             diffs: pd.DataFrame, walls: pd.DataFrame, solve: pd.DataFrame, figs: FigureSet,
             notes: list[str], sweep: Section, no_diff: str | None = None, store: str = "") -> Document:
    """The report's sections, in the paper's order. `no_diff`: why Fig. 4(e) is not drawn (None: it is);
    `store`: the store's URL as it may be shown (no password)."""
    now = datetime.now(UTC)
    intro = [f"Generated {now:%Y-%m-%d %H:%M} UTC by cbfsac {__version__} from {len(frame)} episodes.",
             *provenance(store, runs, frame), _runs_paragraph(runs, frame)]
    pooled = table1[table1["runs"].str.contains(",")]
    if not pooled.empty:
        rows = zip(pooled["label"], pooled["runs"], strict=True)
        intro.append("Rows pooling episodes of several runs: " + "; ".join(f"{a} (runs {b})" for a, b in rows) + ".")
    few = few_note(table1)
    if few is not None:
        # Said first, before any number is read: 1.000 beside the paper's 0.71 means little at N = 3.
        intro.insert(0, f"Caution: {how_many_few(table1)} Table I rows have fewer than {FEW_EPISODES} episodes, "
                        "too few to compare with the paper's figures (see Table I).")
    sections = [
        Section("Table I: success rate", [
            "Success, collision and timeout rates and the BARN score per controller and ZCBF mode. \"95% over "
            "worlds\": the interval of a world-clustered bootstrap (2,000 resamples of the worlds, each with all its "
            "trials: a world's trials are not independent samples); the success rate's Wilson interval (over "
            "episodes) beside it. \"BARN vs best const\": the row's BARN score minus that of its controller's best "
            "constant alpha (the sweep's alphas and the const row), paired on the same worlds, trials and seeds. "
            "The paper's success rate beside.", *([few] if few is not None else []), BARN_SCORE_NOTE,
        ], [TableBlock("Table I", _table_one_display(table1), "Runs: the eval runs whose episodes the row pools.")]),
    ]
    if notes:
        sections.append(Section("Missing or incomplete", notes))
    sections.append(sweep)
    # An empty table would show headers and no rows: say why there is none instead.
    diff_blocks = [] if diffs.empty else [TableBlock("Success difference per world", _diff_display(diffs))]
    said = [] if no_diff is None or no_diff in notes else [f"{no_diff}."]  # a note is printed once, above
    sections.append(Section("Fig. 4(e): where SAC and constant alpha differ", said,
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
