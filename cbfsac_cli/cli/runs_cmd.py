"""`cbfsac runs`: the runs of a store (what ran, whose process owns it, how it ended), one run in full, and
`runs end` for a run whose machine died and which no process will end."""

from __future__ import annotations

import json
import textwrap
from datetime import datetime

import typer
from rich.console import Console

from cbfsac_cli.errors import UsageError

# The store (SQLAlchemy) is imported inside the commands: `cbfsac --help` stays fast.

app = typer.Typer(help="List the store's runs, show one, end a dead one.", invoke_without_command=True,
                  no_args_is_help=False)

_STATUSES = ("running", "done", "failed", "interrupted", "crashed", "probably crashed")


def _short(iso: object) -> str:
    """An ISO time as "MM-DD HH:MM" (UTC), "-" for none: the list's columns fit 80 characters."""
    return "-" if iso is None else datetime.fromisoformat(str(iso)).strftime("%m-%d %H:%M")


def _row(run, episodes: dict[int, int], versions: dict[int, int]) -> dict[str, object]:  # noqa: ANN001 - RunInfo
    from cbfsac_cli.store.engine import masked_passwords
    from cbfsac_cli.store.runs import shown_status

    return {"id": run.id, "kind": run.kind, "command": masked_passwords(run.command), "status": shown_status(run),
            "owner_host": run.owner_host, "owner_pid": run.owner_pid, "started_at": run.started_at.isoformat(),
            "ended_at": None if run.ended_at is None else run.ended_at.isoformat(), "alpha": run.alpha,
            "episodes": episodes.get(run.id, 0), "versions": versions.get(run.id, 0)}


@app.callback()
def runs_list(
    ctx: typer.Context,
    status: str | None = typer.Option(None, "--status", metavar="STATUS",
                                      help=f"Only runs in this status ({', '.join(_STATUSES)})."),
    as_json: bool = typer.Option(False, "--json", help="One JSON array, one object per run."),
) -> None:
    """Every run of the store, oldest first: id, kind, command, status, owner (host / pid), started, ended,
    episodes recorded and policy versions published. A running run whose process on this host is gone is marked
    crashed (shown "probably crashed" where the store is read-only); one owned by another host stays running
    until that host ends it, or `cbfsac runs end ID --reason TEXT --force`."""
    if ctx.invoked_subcommand is not None:
        return
    if status is not None and status not in _STATUSES:
        raise UsageError(f"--status {status!r}: one of {', '.join(_STATUSES)}")
    from cbfsac_cli.store import runs

    engine = ctx.obj.store()
    runs.reap_crashed(engine)
    episodes, versions = runs.run_counts(engine)
    rows = [_row(r, episodes, versions) for r in runs.list_runs(engine)]
    rows = [r for r in rows if status is None or r["status"] == status]
    if as_json:
        typer.echo(json.dumps(rows))
        return
    console = Console(highlight=False)
    console.print(f"{len(rows)} runs" + (f" ({status})" if status else ""))
    header = ("id", "kind", "status", "owner", "started", "ended", "ep.", "ver.")  # episodes, policy versions
    cells = [header] + [(str(r["id"]), str(r["kind"]), str(r["status"]),
                         "-" if r["owner_host"] is None else f"{r['owner_host']}/{r['owner_pid']}",
                         _short(r["started_at"]), _short(r["ended_at"]), str(r["episodes"]), str(r["versions"]))
                        for r in rows]
    widths = [max(len(line[k]) for line in cells) for k in range(len(header))]
    right = {0, 6, 7}  # the numbers

    def line(values: tuple[str, ...]) -> str:
        return "  ".join(v.rjust(w) if k in right else v.ljust(w) for k, (v, w) in enumerate(zip(values, widths,
                                                                                                 strict=True)))
    console.print(line(header).rstrip(), style="bold")
    indent = " " * (widths[0] + 2)
    for r, values in zip(rows, cells[1:], strict=True):
        console.print(line(values).rstrip())
        # the command under its run, whole and indented (as a column it folds into slivers at 80 characters)
        wrapped = textwrap.wrap(str(r["command"]), max(20, console.width - len(indent)), break_on_hyphens=False,
                                break_long_words=False)
        console.print("\n".join(indent + part for part in wrapped), style="dim")


@app.command("show")
def runs_show(ctx: typer.Context, run_id: int = typer.Argument(..., metavar="ID", help="The run's id."),
              as_json: bool = typer.Option(False, "--json", help="One JSON object.")) -> None:
    """One run in full: the list's fields, its alpha (eval runs), its notes and its resolved config."""
    from cbfsac_cli.store import runs

    engine = ctx.obj.store()
    runs.reap_crashed(engine)
    run = runs.find_run(engine, run_id)
    if run is None:
        raise UsageError(f"run {run_id} does not exist (`cbfsac runs` lists them)")
    episodes, versions = runs.run_counts(engine)
    row = _row(run, episodes, versions)
    try:
        notes: object = json.loads(run.notes) if run.notes else None
    except ValueError:
        notes = run.notes
    if as_json:
        typer.echo(json.dumps({**row, "version": run.version, "notes": notes, "config": run.config}))
        return
    console = Console()
    for key in ("id", "kind", "status", "command", "owner_host", "owner_pid", "started_at", "ended_at", "alpha",
                "episodes", "versions"):
        console.print(f"{key:>11}: {'-' if row[key] is None else row[key]}", highlight=False)
    console.print(f"{'version':>11}: {run.version}", highlight=False)
    console.print(f"{'notes':>11}: {json.dumps(notes) if notes is not None else '-'}", highlight=False)


@app.command("end")
def runs_end(
    ctx: typer.Context,
    run_id: int = typer.Argument(..., metavar="ID", help="The run to end."),
    reason: str = typer.Option(..., "--reason", metavar="TEXT", help="Why (kept in the run's notes)."),
    force: bool = typer.Option(False, "--force",
                               help="End a run owned by another host (only that host can tell it is gone)."),
) -> None:
    """Mark a running run crashed, for a run whose process or machine died: a dead learner on a shared store
    otherwise blocks training for its controller. Refused for a run alive on this host (stop it instead), and
    without --force for a run owned by another host."""
    from cbfsac_cli.store import runs

    engine = ctx.obj.store()
    ended = runs.end_crashed(engine, run_id, reason, force)
    typer.echo(f"run {ended.id} ({ended.kind}) marked crashed: {reason}")
