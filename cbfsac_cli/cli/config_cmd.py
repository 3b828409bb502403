"""`cbfsac config ...`: inspect the resolved configuration."""

from __future__ import annotations

import json

import typer
from rich.console import Console
from rich.table import Table

from cbfsac_cli.cli.state import AppState
from cbfsac_cli.config import default_config_path

app = typer.Typer(help="Inspect the resolved configuration (default.toml <- --config files <- --set).",
                  no_args_is_help=True)


def _flatten(data: dict, prefix: str = "") -> list[tuple[str, object]]:
    rows: list[tuple[str, object]] = []
    for key, value in data.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            rows += _flatten(value, f"{name}.")
        else:
            rows.append((name, value))
    return rows


@app.command("show")
def show(ctx: typer.Context,
         as_json: bool = typer.Option(False, "--json", help="Print the resolved config as one JSON object.")) -> None:
    """Print the resolved config: every key with its value."""
    state: AppState = ctx.obj
    data = state.config.model_dump()
    if as_json:
        typer.echo(json.dumps(data, indent=2))
        return
    table = Table(title=f"resolved config (defaults: {default_config_path()})")
    table.add_column("key", style="cyan")
    table.add_column("value")
    for key, value in _flatten(data):
        table.add_row(key, repr(value) if isinstance(value, str) else str(value))
    Console().print(table)
