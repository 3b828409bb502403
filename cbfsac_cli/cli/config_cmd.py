"""`cbfsac config ...`: inspect the resolved configuration."""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

import typer
from rich.console import Console
from rich.table import Table
from rich.text import Text

from cbfsac_cli.cli.state import AppState

app = typer.Typer(help="Inspect the resolved configuration (default.toml <- --config files <- --set).",
                  no_args_is_help=True)

# A unit as default.toml's comments write them: "m", "m/s^2", "1/s", "s/m", "N m", "m and rad", "-" (none).
_SYMBOL = r"(?:1|ms|m|kg|s|rad|deg|Hz|N|nats|units)(?:\^\d)?"
_UNIT = re.compile(rf"-|{_SYMBOL}(?:[ /]{_SYMBOL})*(?: and {_SYMBOL})?")
_SECTION = re.compile(r"^\s*\[([\w.]+)\]\s*(?:#.*)?$")
_KEY = re.compile(r"^\s*(\w+)\s*=")
_SOURCE = re.compile(r"\s*\[([^\[\]]+)\]\s*$")


@dataclass(frozen=True)
class Annotation:
    """What a value's comment in a config file says: "unit, description [source]", each part maybe empty."""

    unit: str = ""
    description: str = ""
    source: str = ""


def _comment(line: str) -> str | None:
    """The text after the first '#' outside a string on a `key = value` line, None when there is none."""
    quote = None
    for i, char in enumerate(line):
        if quote is not None:
            quote = None if char == quote else quote
        elif char in "\"'":
            quote = char
        elif char == "#":
            return line[i + 1:].strip()
    return None


def parse_comment(text: str) -> Annotation:
    """Split "m/s^2, |a| bound of u [Clearpath]" into unit, description and source. The unit is the first
    comma-separated part when it is one ("m", "1/s^2", "-"), or a unit opening a phrase ("s of simulated
    time"); a comment without a unit ("discount [paper VI]") is all description."""
    source = ""
    found = _SOURCE.search(text)
    if found is not None:
        source, text = found.group(1).strip(), text[:found.start()].rstrip()
    head, sep, rest = text.partition(",")
    if _UNIT.fullmatch(head.strip()):
        return Annotation(head.strip(), rest.strip(), source)
    opening = _UNIT.match(text)
    if opening is not None and text[opening.end():opening.end() + 1] == " " and opening.group() != "-":
        return Annotation(opening.group(), text[opening.end():].strip(), source)
    return Annotation("", text, source)


def parse_annotations(text: str) -> dict[str, Annotation]:
    """Dotted key -> the annotation of its value, from a config file's text (lines without a comment
    are left out)."""
    found: dict[str, Annotation] = {}
    section = ""
    for line in text.splitlines():
        header = _SECTION.match(line)
        if header is not None:
            section = header.group(1) + "."
            continue
        key = _KEY.match(line)
        comment = _comment(line) if key is not None else None
        if key is not None and comment is not None:
            found[section + key.group(1)] = parse_comment(comment)
    return found


def _flatten(data: dict, prefix: str = "") -> list[tuple[str, object]]:
    rows: list[tuple[str, object]] = []
    for key, value in data.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            rows += _flatten(value, f"{name}.")
        else:
            rows.append((name, value))
    return rows


def _source(key: str, origins: dict[str, str], notes: dict[str, Annotation], default: str) -> str:
    """Where a value comes from: the default's cited source, or the overlay file / --set that changed it."""
    origin = origins.get(key, default)
    if origin == default:
        return notes.get(key, Annotation()).source
    return origin


@app.command("show")
def show(ctx: typer.Context,
         as_json: bool = typer.Option(False, "--json", help="Print the resolved config as one JSON object."),
         describe: bool = typer.Option(False, "--describe", "-d",
                                       help="Also print each value's description from configs/default.toml.")) -> None:
    """Print the resolved config: every key with its value, unit and source (the paper section, BARN,
    Clearpath or ours, as configs/default.toml cites it; for a value changed by --config or --set, that file
    or option)."""
    from cbfsac_cli.config import config_origins, default_config_path  # pydantic: not at `--help`

    state: AppState = ctx.obj
    data = state.config.model_dump()
    if as_json:
        typer.echo(json.dumps(data, indent=2))
        return
    default = default_config_path()
    notes = parse_annotations(Path(default).read_text(encoding="utf-8"))
    origins = config_origins(state.config_files, state.overrides, robot=state.robot)
    table = Table(title=f"resolved config (defaults: {default})")
    # "fold": a value too long for a narrow terminal (1.5707963267948966) breaks onto the next line, never
    # ending in an ellipsis.
    rows = _flatten(data)
    table.add_column("key", style="cyan", no_wrap=True, min_width=max(len(key) for key, _ in rows))
    table.add_column("value", overflow="fold")
    table.add_column("unit", overflow="fold")
    table.add_column("source", overflow="fold")
    if describe:
        table.add_column("description", overflow="fold")
    for key, value in rows:
        note = notes.get(key, Annotation())
        cells = [key, repr(value) if isinstance(value, str) else str(value), note.unit,
                 _source(key, origins, notes, str(default)), *([note.description] if describe else [])]
        # Text, not markup: comments quote brackets ("u = [a, omega]") that rich would take for style tags.
        table.add_row(*(Text(cell) for cell in cells))
    Console().print(table)
