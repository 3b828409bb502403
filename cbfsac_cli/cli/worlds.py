"""`cbfsac worlds ...`: list, show and import world sets."""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import typer
from rich.console import Console
from rich.table import Table

from cbfsac_cli import __version__
from cbfsac_cli.cli.outputs import output_file, write_with
from cbfsac_cli.cli.state import AppState, command_line
from cbfsac_cli.errors import UsageError

# The world code (numpy, scipy) and the store (SQLAlchemy) are imported inside the commands: `cbfsac --help`
# stays fast.
if TYPE_CHECKING:
    from sqlalchemy import Engine

    from cbfsac_cli.geometry.world import World

app = typer.Typer(
    help="World sets: the project's own 300 generated worlds (train/val/test split) in two families, and "
    "imported BARN sets.\n\n"
    "Families: static (set 'own', alias 'static') and dynamic (set 'dynamic': the same grids and split, with "
    "moving obstacles).\n\n"
    "World specs everywhere: SET:train, SET:val, SET:test, SET:all, SET:3,7,12, SET:0-49, e.g. dynamic:val, "
    "static:test; a bare train, val, test, all or id list means the static family ('own').",
    no_args_is_help=True,
)

_SHORT = {"distance_to_closest_obstacle": "dist", "average_visibility": "vis", "dispersion": "disp",
          "characteristic_dimension": "char.dim", "tortuosity": "tort"}


def _engine_factory(state: AppState, spec: str) -> Callable[[], Engine]:
    """Opens the store when `spec` names a stored set; a store file that does not exist holds no set, so the error
    names the command that imports one (it creates the store) rather than `db upgrade`."""
    def open_engine() -> Engine:
        from cbfsac_cli import worldset
        from cbfsac_cli.store.engine import check_sqlite_directory, display_url, sqlite_file

        check_sqlite_directory(state.db_url)  # a mistyped folder first: importing would not help there
        path = sqlite_file(state.db_url)
        if path is not None and not path.exists():
            name, _ = worldset.parse_world_spec(spec)
            raise UsageError(f"world set {name!r} is not in store {display_url(state.db_url)}, which does not exist "
                             f"yet: import the set with `cbfsac worlds import-barn DIR --name {name}` (DIR a BARN "
                             "folder with grid_files/ and path_files/; it creates the store)")
        return state.store()

    return open_engine


def _split_of(worlds: list[World], splits: dict[str, list[int]] | None) -> dict[int, str]:
    out: dict[int, str] = {}
    for name, ids in (splits or {}).items():
        for i in ids:
            out[i] = name
    return out


def _record(world: World, split: str | None) -> dict[str, object]:
    from cbfsac_cli.geometry import barn
    from cbfsac_cli.geometry.world import METRIC_NAMES

    ot = barn.optimal_time(barn.challenge_path_m(world.path))
    metrics = {name: (None if math.isnan(v) else round(float(v), 6)) for name, v in zip(METRIC_NAMES, world.metrics,
                                                                                       strict=True)}
    return {"set": world.set_name, "family": world.family, "id": world.world_id, "split": split,
            "fill": world.fill, "smoothing": world.smoothing, "optimal_time_s": round(ot, 4), **metrics}


def _caption(records: list[dict[str, object]], project: bool) -> str:
    """Under the table: how many listed worlds each split holds, and (for the project's worlds) the families."""
    from cbfsac_cli import worldset

    counts = {name: sum(1 for r in records if r["split"] == name) for name in worldset.SPLIT_NAMES}
    line = "splits: " + ", ".join(f"{name} {n}" for name, n in counts.items())
    line += f", none {sum(1 for r in records if r['split'] is None)}"
    if project:
        line += "\nfamilies: static (set 'own'), dynamic (same grids and split)"
    return line


@app.command("list")
def list_worlds(
    ctx: typer.Context,
    spec: str = typer.Argument("all", help="World spec, e.g. test, val, own:0-49, dynamic:val, barn:all."),
    as_json: bool = typer.Option(False, "--json", help="Print a JSON array, one object per world."),
) -> None:
    """List worlds with their family, split and the five BARN difficulty metrics (cell units)."""
    from cbfsac_cli.geometry.world import METRIC_NAMES
    from cbfsac_cli.runtime import worlds as world_runtime

    state: AppState = ctx.obj
    worlds = world_runtime.resolve(spec, _engine_factory(state, spec))
    set_name = worlds[0].set_name
    project = not world_runtime.needs_store(set_name)
    engine = None if project else state.store()
    split_of = _split_of(worlds, world_runtime.set_splits(set_name, engine))
    records = [_record(w, split_of.get(w.world_id)) for w in worlds]
    if as_json:
        typer.echo(json.dumps(records))
        return
    table = Table(title=f"{len(records)} worlds of set '{set_name}', family {worlds[0].family} ({spec})",
                  caption=_caption(records, project))
    for col in ("id", "split", "fill", "s", *(_SHORT[m] for m in METRIC_NAMES), "OT (s)"):
        table.add_column(col, justify="right")
    for r in records:
        metrics = ["-" if r[m] is None else f"{r[m]:.3f}" for m in METRIC_NAMES]
        table.add_row(str(r["id"]), r["split"] or "-", "-" if r["fill"] is None else f"{r['fill']:.2f}",
                      "-" if r["smoothing"] is None else str(r["smoothing"]), *metrics, f"{r['optimal_time_s']:.2f}")
    Console().print(table)


@app.command("show")
def show(
    ctx: typer.Context,
    world_id: str = typer.Argument(..., metavar="ID",
                                   help="One world: 7 (own set) or SET:ID, e.g. dynamic:7, barn:42."),
    png: Path | None = typer.Option(None, "--png", metavar="FILE",
                                    help="Also write a PNG with obstacles, start, goal and the A* path."),
) -> None:
    """Draw one world in the terminal (travel upward) and optionally as a PNG."""
    from cbfsac_cli.geometry.world import METRIC_NAMES
    from cbfsac_cli.report.world_plot import world_png, world_text
    from cbfsac_cli.runtime import worlds as world_runtime

    state: AppState = ctx.obj
    if png is not None:
        output_file(png, "--png")  # before anything is drawn
    worlds = world_runtime.resolve(world_id, _engine_factory(state, world_id))
    if len(worlds) != 1:
        raise UsageError(f"worlds show takes one world, {world_id!r} names {len(worlds)}")
    world = worlds[0]
    console = Console()
    console.print(f"[bold]{world.key}[/bold]  family {world.family}  fill {world.fill}  smoothing {world.smoothing}")
    console.print(world_text(world), highlight=False)
    metrics = ", ".join(f"{_SHORT[m]} {v:.3f}" for m, v in zip(METRIC_NAMES, world.metrics, strict=True))
    console.print(f"metrics: {metrics}")
    if png is not None:
        console.print(f"wrote {write_with('--png', png, lambda: world_png(world, png))}")


def _ids_option(text: str | None, what: str) -> list[int]:
    from cbfsac_cli import worldset

    if not text:
        return []
    _, selector = worldset.parse_world_spec(text)
    if isinstance(selector, str):
        raise UsageError(f"--{what} takes world ids such as 0-39 or 3,7,12, not {text!r}")
    return selector


@app.command("import-barn")
def import_barn(
    ctx: typer.Context,
    directory: Path = typer.Argument(..., metavar="DIR", help="A BARN directory with grid_files/ and path_files/."),
    name: str = typer.Option(..., "--name", help="Name of the world set in the store, e.g. barn."),
    train: str | None = typer.Option(None, "--train", metavar="IDS", help="Ids of a train split, e.g. 1-100."),
    test: str | None = typer.Option(None, "--test", metavar="IDS", help="Ids of a test split."),
    replace: bool = typer.Option(False, "--replace", help="Overwrite an existing set of this name."),
) -> None:
    """Import real BARN worlds (grid, path, metrics files) into the store as a named set.

    Each world keeps its BARN file index as id (grid_42.npy is world 42). Every file is checked first; a bad
    file stops the import with its name and nothing is stored.
    """
    from cbfsac_cli import worldset
    from cbfsac_cli.store import runs
    from cbfsac_cli.store import worlds as world_store

    state: AppState = ctx.obj
    if worldset.project_family(name) is not None:
        raise UsageError(f"--name {name!r} names the project's own worlds ({', '.join(worldset.PROJECT_SETS)}); "
                         "choose another name")
    worlds = worldset.read_barn_dir(directory, set_name=name)
    splits = {i: "train" for i in _ids_option(train, "train")}
    for i in _ids_option(test, "test"):
        if i in splits:
            raise UsageError(f"world {i} is in both --train and --test")
        splits[i] = "test"
    engine = state.store(create=True)
    run_id = runs.start_run(engine, "import", command_line(), state.config.to_json(), __version__)
    try:
        count = world_store.save_world_set(engine, name, worlds, splits or None, replace=replace)
    except KeyboardInterrupt:
        runs.end_run(engine, run_id, "interrupted")
        raise
    except BaseException as exc:
        runs.end_run(engine, run_id, "failed", reason=runs.failure_reason(exc))
        raise
    runs.end_run(engine, run_id, "done")
    Console().print(f"imported {count} worlds from {directory} as set '{name}'"
                    + (f" ({sum(1 for s in splits.values() if s == 'train')} train, "
                       f"{sum(1 for s in splits.values() if s == 'test')} test)" if splits else " (no split)"))
