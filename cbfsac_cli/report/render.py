"""Writers for the report: one self-contained HTML file, markdown with figure files beside it, CSV tables.

The report is a small document model (sections of paragraphs, tables and figures) rendered twice, so the HTML
and the markdown can never say different things. No template engine: every piece of text goes through
`html.escape` (HTML) or `_md_cell` (markdown tables) on its way out.
"""

from __future__ import annotations

import base64
import html
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd


@dataclass(frozen=True)
class TableBlock:
    """A table to show (already in display form: strings or numbers) with a title and a caption."""

    title: str
    frame: pd.DataFrame
    caption: str = ""


@dataclass(frozen=True)
class FigureBlock:
    """A PNG file to show, with a title and a caption."""

    title: str
    path: Path
    caption: str = ""


@dataclass
class Section:
    """A titled part of the report: paragraphs first, then tables and figures in order."""

    title: str
    paragraphs: list[str] = field(default_factory=list)
    blocks: list[TableBlock | FigureBlock] = field(default_factory=list)


@dataclass
class Document:
    """The whole report."""

    title: str
    paragraphs: list[str] = field(default_factory=list)
    sections: list[Section] = field(default_factory=list)


def format_cell(value: object, digits: int = 3) -> str:
    """A cell as text: floats to `digits` decimals, missing values (None, NaN) as '-'."""
    if value is None:
        return "-"
    if isinstance(value, float):
        return "-" if math.isnan(value) else f"{value:.{digits}f}"
    return str(value)


def interval_text(low: object, high: object, digits: int = 2) -> str:
    """An interval as compact text for a narrow column, "low-high" with leading zeros dropped (.84-.98); '-' when a
    bound is missing."""
    cells = [format_cell(v if v is None else float(v), digits) for v in (low, high)]  # type: ignore[arg-type]
    if "-" in cells:
        return "-"
    return "-".join(c.removeprefix("0") for c in cells)


def with_interval(value: object, low: object, high: object, digits: int = 3) -> str:
    """A figure, and on the line below its interval (interval_text); the figure alone without one."""
    bounds = interval_text(low, high, 1 if digits == 1 else 2)
    return format_cell(value, digits) if bounds == "-" or value is None else f"{format_cell(value, digits)}\n{bounds}"


_CSS = """
body { font-family: system-ui, sans-serif; max-width: 1100px; margin: 2em auto; padding: 0 1em; color: #222; }
table { border-collapse: collapse; margin: 0.5em 0; font-size: 0.9em; }
.table-wrap { overflow-x: auto; max-width: 100%; margin-bottom: 1em; }
th, td { border: 1px solid #bbb; padding: 0.25em 0.6em; text-align: right; } td { white-space: nowrap; }
th { background: #eee; } td:first-child, th:first-child { text-align: left; }
figure { margin: 1em 0 2em; } figcaption { font-size: 0.85em; color: #555; }
img { max-width: 100%; } .caption { font-size: 0.85em; color: #555; }
"""


def _html_table(block: TableBlock) -> list[str]:
    """A <table> with an escaped header and cells."""
    head = "".join(f"<th>{html.escape(str(c))}</th>" for c in block.frame.columns)
    # The wrapper scrolls a table wider than the page inside itself instead of widening the page.
    lines = [f"<h3>{html.escape(block.title)}</h3>", '<div class="table-wrap">', "<table>",
             f"<thead><tr>{head}</tr></thead>", "<tbody>"]
    for row in block.frame.itertuples(index=False):
        cells = "".join(f"<td>{html.escape(format_cell(v))}</td>" for v in row)
        lines.append(f"<tr>{cells}</tr>")
    lines += ["</tbody>", "</table>", "</div>"]
    if block.caption:
        lines.append(f'<p class="caption">{html.escape(block.caption)}</p>')
    return lines


def _html_figure(block: FigureBlock) -> list[str]:
    """A <figure> whose PNG is embedded as a base64 data URI, so the HTML file needs nothing beside it."""
    data = base64.b64encode(Path(block.path).read_bytes()).decode("ascii")
    alt = html.escape(block.title, quote=True)
    return [f"<figure><h3>{html.escape(block.title)}</h3>", f'<img alt="{alt}" src="data:image/png;base64,{data}">',
            f"<figcaption>{html.escape(block.caption)}</figcaption></figure>"]


def render_html(doc: Document) -> str:
    """The document as one self-contained HTML page."""
    title = html.escape(doc.title)
    lines = ["<!DOCTYPE html>", '<html lang="en">', "<head>", '<meta charset="utf-8">', f"<title>{title}</title>",
             f"<style>{_CSS}</style>", "</head>", "<body>", f"<h1>{title}</h1>"]
    lines += [f"<p>{html.escape(p)}</p>" for p in doc.paragraphs]
    for section in doc.sections:
        lines.append(f"<section><h2>{html.escape(section.title)}</h2>")
        lines += [f"<p>{html.escape(p)}</p>" for p in section.paragraphs]
        for block in section.blocks:
            lines += _html_table(block) if isinstance(block, TableBlock) else _html_figure(block)
        lines.append("</section>")
    lines += ["</body>", "</html>", ""]
    return "\n".join(lines)


def _md_cell(value: object) -> str:
    """A markdown table cell: a '|' would end the cell and a newline the row."""
    return format_cell(value).replace("|", "\\|").replace("\n", " ")


def _md_table(block: TableBlock) -> list[str]:
    """A GitHub-flavoured markdown table."""
    columns = [_md_cell(c) for c in block.frame.columns]
    lines = [f"### {block.title}", "", "| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(_md_cell(v) for v in row) + " |" for row in block.frame.itertuples(index=False)]
    return [*lines, "", *([f"*{block.caption}*", ""] if block.caption else [])]


def render_markdown(doc: Document, base: Path) -> str:
    """The document as markdown; figures are linked relative to `base` (the directory of the .md file)."""
    lines = [f"# {doc.title}", "", *[line for p in doc.paragraphs for line in (p, "")]]
    for section in doc.sections:
        lines += [f"## {section.title}", "", *[line for p in section.paragraphs for line in (p, "")]]
        for block in section.blocks:
            if isinstance(block, TableBlock):
                lines += _md_table(block)
                continue
            link = Path(block.path).resolve().relative_to(Path(base).resolve()).as_posix()
            lines += [f"### {block.title}", "", f"![{block.title}]({link})", ""]
            lines += [f"*{block.caption}*", ""] if block.caption else []
    return "\n".join(lines)


def write_csvs(frames: Mapping[str, pd.DataFrame], out_dir: Path) -> list[Path]:
    """Each frame as `<name>.csv` in `out_dir` (raw values, no index); the paths written."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, frame in frames.items():
        path = out_dir / f"{name}.csv"
        frame.to_csv(path, index=False)
        paths.append(path)
    return paths
