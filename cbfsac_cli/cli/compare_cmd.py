"""`cbfsac compare RUN_A RUN_B`: B against A on the (world, trial, seed) pairs both eval runs hold."""

from __future__ import annotations

import json

import typer
from rich import box
from rich.console import Console
from rich.table import Table

from cbfsac_cli.cli.state import AppState
from cbfsac_cli.errors import UsageError

_RUN_HELP = ("Eval run id, or ID:CONTROLLER/CBF for one row of a run that holds several (an `eval --matrix` run), "
             "e.g. 7:mpc/sac.")


def compare_command(
    ctx: typer.Context,
    run_a: str = typer.Argument(..., metavar="RUN_A", help="The reference. " + _RUN_HELP),
    run_b: str = typer.Argument(..., metavar="RUN_B", help="The one compared with it. " + _RUN_HELP),
    seed: int = typer.Option(0, "--seed", help="Seed of the bootstrap's resampling."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object instead of a table."),
) -> None:
    """Compare two eval runs episode by episode: on the (world, trial, seed) pairs both hold, the differences
    B - A in success rate, collision rate and BARN score, the time-to-goal ratio B / A where both reached the
    goal, and how many pairs only A, only B or neither finished; each figure with its 95 % interval over worlds
    (a bootstrap that resamples worlds with all their pairs). Runs with no common pair are refused."""
    from cbfsac_cli.report.compare import compare

    state: AppState = ctx.obj
    first, second = _parse(run_a), _parse(run_b)
    engine = state.store()
    (label_a, frame_a), (label_b, frame_b) = _episodes(engine, *first), _episodes(engine, *second)
    result = compare(frame_a, frame_b, seed=seed)
    if as_json:
        typer.echo(json.dumps({"a": {"run": run_a, "row": label_a}, "b": {"run": run_b, "row": label_b},
                               **result.as_dict()}))
        return
    Console().print(_table(result, f"{run_a} ({label_a})", f"{run_b} ({label_b})"))


def _parse(spec: str) -> tuple[int, tuple[str, str] | None]:
    """'7' -> (7, None); '7:mpc/sac' -> (7, ('mpc', 'sac'))."""
    run, _, row = spec.partition(":")
    if not run.isdigit():
        raise UsageError(f"run {spec!r}: expected an eval run id such as 7, or 7:mpc/sac")
    if not row:
        return int(run), None
    controller, _, cbf = row.partition("/")
    if not controller or not cbf:
        raise UsageError(f"run {spec!r}: a row is CONTROLLER/CBF, such as 7:mpc/sac")
    return int(run), (controller.lower(), cbf.lower())


def _episodes(engine, run_id: int, row: tuple[str, str] | None):  # noqa: ANN001, ANN202
    """(row label, the run's episodes of that row); UsageError for an unknown run or an ambiguous one. A sweep
    run's label carries its alpha."""
    from cbfsac_cli.report.gather import sweep_alphas
    from cbfsac_cli.report.tables import ROW_KEY, normalise
    from cbfsac_cli.store import episodes as episode_store
    from cbfsac_cli.store import list_runs

    frame = episode_store.episodes_frame(engine, [run_id])
    if frame.empty:
        raise UsageError(f"run {run_id} has no episodes in this store (`cbfsac report` lists the eval runs)")
    frame = normalise(frame)
    if row is not None:
        frame = frame[(frame["controller"] == row[0]) & (frame["cbf_mode"] == row[1])]
        if frame.empty:
            raise UsageError(f"run {run_id} has no {row[0]}/{row[1]} episodes")
    rows = frame.drop_duplicates(ROW_KEY)
    if len(rows) > 1:
        choices = ", ".join(f"{run_id}:{c}/{m}" for c, m in rows[["controller", "cbf_mode"]].itertuples(index=False))
        raise UsageError(f"run {run_id} holds several rows; name one: {choices}")
    alpha = sweep_alphas(list_runs(engine, kind="eval")).get(run_id)
    label = str(rows["label"].iloc[0])
    return (label if alpha is None else f"{label} {alpha:g}"), frame


def _table(result, name_a: str, name_b: str) -> Table:  # noqa: ANN001
    """The comparison as a rich table: a figure per line, A, B, B - A and its interval over worlds."""
    def sign(v: float) -> str:
        return "-" if v != v else f"{v:+.3f}"

    def plain(v: float, digits: int = 3) -> str:
        return "-" if v != v else f"{v:.{digits}f}"

    table = Table(title=f"B = {name_b} against A = {name_a}", box=box.SIMPLE_HEAD, collapse_padding=True,
                  pad_edge=False, caption=f"{result.pairs} common (world, trial, seed) pairs in {result.worlds} "
                  f"worlds; intervals: 95 % over worlds (bootstrap resampling worlds with all their pairs)")
    for name in ("", "A", "B", "B - A", "95 % over worlds"):
        table.add_column(name, justify="left" if not name else "right", no_wrap=True)
    for name, d in (("success rate", result.success), ("collision rate", result.collision),
                    ("BARN score", result.barn_score)):
        table.add_row(name, plain(d.a), plain(d.b), sign(d.difference),
                      f"[{sign(d.interval[0])}, {sign(d.interval[1])}]")
    low, high = result.time_ratio_interval
    table.add_row(f"time to goal B / A ({result.both_succeed} both)", "", "", plain(result.time_ratio),
                  f"[{plain(low)}, {plain(high)}]")
    table.add_row("finished: A only / B only", "", "", f"{result.a_only} / {result.b_only}", "")
    table.add_row("both failed / both finished", "", "", f"{result.both_fail} / {result.both_succeed}", "")
    return table
