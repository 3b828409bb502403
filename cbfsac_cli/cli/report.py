"""`cbfsac report`: the paper's Table I, figures and CSVs from the eval runs in the store."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import typer
from rich import box
from rich.console import Console
from rich.table import Table
from rich.text import Text

from cbfsac_cli.cli.outputs import output_dir, writing
from cbfsac_cli.cli.state import AppState, hint

# The report (pandas, matplotlib) and the store (SQLAlchemy) are imported inside the command: `cbfsac --help`
# stays fast.
if TYPE_CHECKING:
    from cbfsac_cli.report.build import ReportResult


def report_command(
    ctx: typer.Context,
    eval_run: list[int] = typer.Option([], "--eval-run", metavar="ID",
                                       help="Eval run to include; repeatable (default: every eval run)."),
    out: Path = typer.Option(Path("report"), "--out", metavar="DIR", help="Directory for the report files."),
    fmt: str = typer.Option("all", "--format", metavar="html|md|all",
                            help="report.html (self-contained), report.md (+ figures/), or both."),
) -> None:
    """Build Table I (rates and BARN scores with 95% intervals over worlds, the success rate's Wilson interval,
    the paper's figure beside), the alpha sweep (rates against constant alpha from `cbfsac sweep` runs, beside
    the SAC / schedule rows), Fig. 4(e), alpha(t)/h(t), trajectory and timing figures, as HTML and/or markdown
    plus CSV files of every table."""
    from cbfsac_cli.report import build
    from cbfsac_cli.runtime.worlds import load_set

    state: AppState = ctx.obj
    build.check_format(fmt)  # before opening the store: a typo should not wait for it
    output_dir(out, "--out")
    engine = state.store()
    # The worlds as every command loads them (own set from package data, others from the store): the report
    # sits below runtime and is handed the loader.
    with writing("--out", out):
        result = build.build_report(engine, eval_run or None, out, fmt,
                                    world_loader=lambda name: load_set(name, engine))
    console = Console()
    if result.table1.empty:
        console.print("Table I: no eval runs besides the sweep's (the report's notes say which commands fill it)")
    else:
        console.print(table_one_rich(result))
    against = against_best_rich(result)
    if against is not None:
        console.print(against)
    if not result.sweep.empty:
        console.print(sweep_rich(result))
    for note in result.notes:
        # Text, not markup: a note may quote brackets (e.g. a list of world sets) that rich would swallow.
        console.print(Text.assemble(("note: ", "yellow"), hint(ctx, note)))
    written = [p for p in (result.html, result.markdown) if p is not None] + list(result.csvs.values())
    console.print("wrote " + ", ".join(str(p) for p in written), highlight=False)


def table_one_rich(result: ReportResult) -> Table:
    """Table I as a rich table, the paper's figure in the last column."""
    from cbfsac_cli.report import build
    from cbfsac_cli.report.render import format_cell, interval_text, with_interval

    # Light borders and short headers: the table should fit an 80-column terminal without wrapping a row.
    # Two decimals (as the paper prints them; the files keep full precision) and short headers.
    title = f"Table I (eval runs {', '.join(map(str, result.table1_run_ids))})"
    few = not build.few_rows(result.table1).empty
    # The caption says what a marked N and the BARN column mean: 1.00 beside the paper's 0.71 at N = 3 is noise.
    caption = (f"* fewer than {build.FEW_EPISODES} episodes: too few to compare with the paper\n" if few else "")
    # one space between columns: the two BARN columns and the runs fit 80 columns with the longest row label;
    # below each figure its 95 % interval over worlds
    table = Table(title=title, box=box.SIMPLE_HEAD, collapse_padding=True, pad_edge=False, padding=(0, 0),
                  caption=caption + "below each figure: its 95 % interval over worlds; Wilson: the success rate's "
                  "over episodes\nBARN score: at most 0.5 (a success within 2 OT); 4 OT: the 2022-2023 score, T "
                  "clipped at 4 OT, at most 0.25")
    for name in ("Row", "N", "Success", "Wilson", "Coll", "Tout", "BARN", "4 OT", "Paper", "Runs"):
        table.add_column(name, justify="left" if name in ("Row", "Runs") else "right", no_wrap=name != "Runs")
    for row in result.table1.itertuples(index=False):
        r = row._asdict()
        cells = [with_interval(r[name], r[f"{name}_world_low"], r[f"{name}_world_high"], 2)
                 for name in ("success_rate", "collision_rate", "timeout_rate", "mean_barn_score")]
        n = f"{row.episodes}*" if row.episodes < build.FEW_EPISODES else str(row.episodes)
        table.add_row(row.label, n, cells[0], interval_text(row.ci_low, row.ci_high), *cells[1:],
                      format_cell(row.mean_barn_score_4ot, 2), format_cell(row.paper_success_rate, 2), row.runs)
    return table


def against_best_rich(result: ReportResult) -> Table | None:
    """Each Table I row against its controller's best constant alpha, paired; None when no row has one."""
    rows = result.table1
    if "best_const" not in rows or rows["barn_vs_best"].isna().all():
        return None
    table = Table(title="Against the best constant alpha of the same controller (paired: row - best)",
                  box=box.SIMPLE_HEAD, collapse_padding=True, pad_edge=False,
                  caption="95 % intervals over worlds; best: the highest BARN score among the sweep's alphas and "
                  "the const row")
    for name in ("Row", "Best", "Pairs", "BARN", "95 %", "Success", "95 % "):
        table.add_column(name, justify="left" if name in ("Row", "Best") else "right", no_wrap=True)
    for r in rows.to_dict("records"):
        if r["barn_vs_best"] != r["barn_vs_best"]:
            continue
        table.add_row(r["label"], str(r["best_const"]), str(int(r["best_const_pairs"])), f"{r['barn_vs_best']:+.3f}",
                      f"[{r['barn_vs_best_low']:+.3f}, {r['barn_vs_best_high']:+.3f}]", f"{r['success_vs_best']:+.3f}",
                      f"[{r['success_vs_best_low']:+.2f}, {r['success_vs_best_high']:+.2f}]")
    return table


def sweep_rich(result: ReportResult) -> Table:
    """The alpha sweep as a rich table: a row per (controller, alpha)."""
    from cbfsac_cli.report.render import interval_text, with_interval

    swept = sorted({int(r) for runs in result.sweep["runs"] for r in str(runs).split(", ") if r})
    table = Table(title=f"Alpha sweep (constant-alpha ZCBF; eval runs {', '.join(map(str, swept))})",
                  box=box.SIMPLE_HEAD, collapse_padding=True,
                  pad_edge=False, caption="below each figure: its 95 % interval over worlds; Wilson: the success "
                  "rate's over episodes")
    for name in ("Ctrl", "alpha", "N", "Success", "Wilson", "Coll", "Tout", "BARN", "Runs"):
        table.add_column(name, justify="left" if name in ("Ctrl", "Runs") else "right", no_wrap=name != "Runs")
    for row in result.sweep.itertuples(index=False):
        r = row._asdict()
        cells = [with_interval(r[name], r[f"{name}_world_low"], r[f"{name}_world_high"], 2)
                 for name in ("success_rate", "collision_rate", "timeout_rate", "mean_barn_score")]
        table.add_row(row.label, f"{row.alpha:g}", str(row.episodes), cells[0], interval_text(row.ci_low, row.ci_high),
                      *cells[1:], row.runs)
    return table
