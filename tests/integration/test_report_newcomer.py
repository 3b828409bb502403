"""What a newcomer reads in `cbfsac report` on a small store: rows with few episodes are marked as such, the
BARN score's range is explained, a constant alpha is drawn as a readable value, the alpha bounds and units are
shown, Fig. 4(e) without differences is a sentence rather than an empty table, and every table has human
headers and stays inside the page."""

from __future__ import annotations

import re
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
import typer
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from sqlalchemy import Engine
from typer.testing import CliRunner

from cbfsac_cli.cli.report import report_command
from cbfsac_cli.cli.state import AppState
from cbfsac_cli.report import figures
from cbfsac_cli.report.build import build_report
from cbfsac_cli.store import make_engine, record_episode, start_run, upgrade

BOUNDS = {"mpc": {"alpha_min": 0.1, "alpha_max": 3.0}, "pd": {"alpha_min": 0.5, "alpha_max": 2.5}}
#: A run config as `cbfsac eval` stores it, reduced to what the report reads.
CONFIG = {"robot": {"r_v": 0.333}, "zcbf": BOUNDS}


def trace(alpha: np.ndarray, d_o: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """A trace of len(alpha) cycles up the corridor; d_o 0.8 m unless given."""
    n = alpha.size
    t = np.arange(n) * 0.1
    d_o = np.full(n, 0.8) if d_o is None else d_o
    zeros = np.zeros(n)
    return {"t": t, "x": np.full(n, -2.25), "y": 3.0 + 0.3 * t, "theta": np.full(n, np.pi / 2), "v": np.ones(n),
            "omega": zeros, "alpha": alpha, "h": d_o - 0.333, "d_o": d_o, "rho": t / t[-1], "a_nom": zeros,
            "omega_nom": zeros, "a_cmd": zeros, "omega_cmd": zeros, "clearance": d_o - 0.2, "intervened": zeros,
            "solve_ms": np.full(n, 1.0)}


def add(engine: Engine, run: int, controller: str, mode: str, world: int, outcome: str,
        alpha: np.ndarray | None = None, d_o: np.ndarray | None = None) -> int:
    """One episode with a trace; alpha constant 1.0 for const rows, varying for SAC rows unless given."""
    if alpha is None:
        alpha = np.full(30, 1.0) if mode == "const" else 0.5 + 0.4 * np.sin(np.arange(30) * 0.2)
    meta = {"world_set": "own", "world_id": world, "controller": controller, "cbf_mode": mode, "outcome": outcome,
            "robot": "jackal", "seed": 0, "trial": 0, "sim_time": 20.0, "path_length": 10.0, "min_clearance": 0.1,
            "barn_score": 0.5 if outcome == "success" else 0.0, "wall_time": 2.0, "steps": 30,
            "solve_ms_median": 0.7}
    return record_episode(engine, run, meta, trace=trace(alpha, d_o))


def new_store(tmp_path: Path) -> Engine:
    engine = make_engine(f"sqlite:///{tmp_path / 'newcomer.db'}")
    upgrade(engine)
    return engine


@pytest.fixture
def captured(monkeypatch: pytest.MonkeyPatch) -> dict[str, Figure]:
    """Every figure the report saves, by file stem, kept open for inspection (the PNGs are still written)."""
    figs: dict[str, Figure] = {}
    save = figures._save

    def keep(fig: Figure, out: Path) -> Path:
        figs[Path(out).stem] = fig
        return save(fig, out)

    monkeypatch.setattr(figures, "_save", keep)
    return figs


class _Tables(HTMLParser):
    """Header cells, body cells, and whether each <table> sits inside a scrolling wrapper."""

    def __init__(self) -> None:
        super().__init__()
        self.headers: list[str] = []
        self.cells: list[str] = []
        self.wrapped: list[bool] = []
        self._open: list[str] = []  # classes of the open <div>s
        self._cell: list[str] | None = None

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        if tag == "div":
            self._open.append(dict(attrs).get("class") or "")
        elif tag == "table":
            self.wrapped.append("table-wrap" in self._open)
        elif tag in ("th", "td"):
            self._cell = self.headers if tag == "th" else self.cells
            self._cell.append("")

    def handle_endtag(self, tag: str) -> None:
        if tag == "div":
            self._open.pop()
        elif tag in ("th", "td"):
            self._cell = None

    def handle_data(self, data: str) -> None:
        if self._cell is not None:
            self._cell[-1] += data


def _parse(html: str) -> _Tables:
    parser = _Tables()
    parser.feed(html)
    parser.close()
    return parser


def _section(html: str, title: str) -> str:
    """The HTML of the section titled `title`."""
    return next(part for part in html.split("<section>") if part.startswith(f"<h2>{title}</h2>"))


def test_rows_with_few_episodes_are_marked_and_said_at_the_top(tmp_path: Path) -> None:
    engine = new_store(tmp_path)
    few = start_run(engine, "eval", "cbfsac eval --controller mpc --cbf none", CONFIG, "0.1.0")
    for world in range(3):
        add(engine, few, "mpc", "none", world, "success")
    many = start_run(engine, "eval", "cbfsac eval --controller pd --cbf none", CONFIG, "0.1.0")
    for world in range(50):  # build.FEW_EPISODES: no longer few
        add(engine, many, "pd", "none", world, "success" if world % 2 else "collision")
    result = build_report(engine, None, tmp_path / "out", "all", trace_sample=4)
    html = result.html.read_text(encoding="utf-8")
    tables = _parse(html)
    # The marker sits in the row of the 3-episode row only: 1.000 beside the paper's 0.71 is not a result.
    row = tables.cells[tables.cells.index("MPC no ZCBF"):tables.cells.index("PD no ZCBF")]
    assert "few episodes" in row
    assert "few episodes" not in tables.cells[tables.cells.index("PD no ZCBF"):][:12]
    intro = html[html.index("</h1>"):html.index("<section>")]
    assert "Caution: 1 of 2 Table I rows have fewer than 50 episodes" in intro
    table_one = _section(html, "Table I: success rate")
    assert "MPC no ZCBF N = 3" in table_one and "fewer than 50 episodes" in table_one
    # The BARN score's range, in words, beside the table: its maximum is 0.5.
    assert "maximum is 0.5" in table_one and "BARN (max 0.5)" in tables.headers
    md = result.markdown.read_text(encoding="utf-8")
    assert "few episodes" in md and "maximum is 0.5" in md


def test_terminal_table_one_marks_few_episodes(tmp_path: Path) -> None:
    engine = new_store(tmp_path)
    run = start_run(engine, "eval", "cbfsac eval --controller mpc --cbf const", CONFIG, "0.1.0")
    for world in range(3):
        add(engine, run, "mpc", "const", world, "success")
    app = typer.Typer()

    @app.callback()
    def options(ctx: typer.Context) -> None:
        ctx.obj = AppState(db_url=str(engine.url))

    app.command("report")(report_command)
    out = CliRunner().invoke(app, ["report", "--out", str(tmp_path / "cli"), "--format", "md"],
                             env={"COLUMNS": "80"})
    assert out.exit_code == 0, out.output
    line = next(line for line in out.output.splitlines() if line.strip().startswith("MPC const alpha"))
    assert re.search(r"\b3\*\s", line), line
    assert "* fewer than 50 episodes: too few to compare with the paper" in out.output
    assert "BARN score: at most 0.5" in out.output


def _colourbar(fig: Figure) -> tuple[LineCollection, object]:
    """The path (a LineCollection on the map axes) and the colour bar's axes of a trajectory figure."""
    fig.canvas.draw()  # tick labels and the offset text are set at draw time
    path = next(c for ax in fig.axes for c in ax.collections if isinstance(c, LineCollection))
    bar = next(ax for ax in fig.axes if ax.get_ylabel() == "alpha [1/s]")
    return path, bar


def test_constant_alpha_path_reads_as_its_value_within_the_bounds(tmp_path: Path,
                                                                  captured: dict[str, Figure]) -> None:
    engine = new_store(tmp_path)
    run = start_run(engine, "eval", "cbfsac eval --controller mpc --cbf const --alpha 0.5", CONFIG, "0.1.0")
    add(engine, run, "mpc", "const", 0, "success", alpha=np.full(30, 0.5))
    build_report(engine, None, tmp_path / "out", "md", trace_sample=2)
    path, bar = _colourbar(captured["trajectory"])
    # No offset text ("1e-6+5e-1") and plain labels: the bar spans the controller's bounds [0.1, 3].
    assert bar.yaxis.get_offset_text().get_text() == ""
    assert bar.get_ylim() == pytest.approx((0.1, 3.0))
    labels = [t.get_text() for t in bar.get_yticklabels() if t.get_text()]
    assert "0.5" in labels and all(0.1 <= float(text) <= 3.0 for text in labels)
    # The path is coloured at 0.5 inside [0.1, 3], not at the scale's dark end (which reads as alpha = 0).
    assert path.norm(0.5) == pytest.approx((0.5 - 0.1) / 2.9)
    legend = [t.get_text() for ax in captured["trajectory"].axes if ax.get_legend() for t in ax.get_legend().texts]
    assert "path: alpha = 0.5 1/s (constant)" in legend


def test_constant_alpha_without_known_bounds_still_gets_a_readable_scale(tmp_path: Path,
                                                                         captured: dict[str, Figure]) -> None:
    engine = new_store(tmp_path)
    run = start_run(engine, "eval", "cbfsac eval --controller pd --cbf const", {"robot": {"r_v": 0.333}}, "0.1.0")
    add(engine, run, "pd", "const", 0, "success", alpha=np.full(30, 0.5))
    build_report(engine, None, tmp_path / "out", "md", trace_sample=2)
    path, bar = _colourbar(captured["trajectory"])
    assert bar.yaxis.get_offset_text().get_text() == ""
    low, high = bar.get_ylim()
    assert high - low > 0.1 and low < 0.5 < high
    assert path.norm(0.5) == pytest.approx(0.5)  # centred, not at either end


def test_alpha_plot_draws_the_bounds_and_h_has_units(tmp_path: Path, captured: dict[str, Figure]) -> None:
    engine = new_store(tmp_path)
    run = start_run(engine, "eval", "cbfsac eval --controller pd --cbf sac", CONFIG, "0.1.0")
    add(engine, run, "pd", "sac", 0, "success")
    result = build_report(engine, None, tmp_path / "out", "md", trace_sample=2)
    ax_alpha, ax_h = captured["alpha_h"].axes[:2]
    levels = {round(float(line.get_ydata()[0]), 6) for line in ax_alpha.get_lines()
              if len(set(np.asarray(line.get_ydata(), dtype=float))) == 1}
    assert {0.5, 2.5} <= levels  # zcbf.pd.alpha_min / alpha_max of the run's config
    assert ax_h.get_ylabel() == "h(t) [m]"
    assert "the alpha bounds [0.5, 2.5] 1/s" in result.markdown.read_text(encoding="utf-8")


def test_a_one_cycle_gap_prints_one_time(tmp_path: Path) -> None:
    engine = new_store(tmp_path)
    run = start_run(engine, "eval", "cbfsac eval --controller mpc --cbf sac", CONFIG, "0.1.0")
    d_o = np.full(30, 0.8)
    d_o[15] = 0.35  # one cycle (t = 1.5 s) below r_v + 0.1
    d_o[20:23] = 0.4
    add(engine, run, "mpc", "sac", 0, "success", d_o=d_o)
    md = build_report(engine, None, tmp_path / "out", "md", trace_sample=2).markdown.read_text(encoding="utf-8")
    assert "r_v = 0.333 m): 1.5 s, 2.0-2.2 s." in md
    assert "1.5-1.5 s" not in md


def test_fig_4e_without_differences_is_a_sentence_with_the_true_world_count(tmp_path: Path) -> None:
    engine = new_store(tmp_path)
    run = start_run(engine, "eval", "cbfsac eval --matrix", CONFIG, "0.1.0")
    for controller in ("mpc", "pd"):
        for world in range(3):
            for mode in ("const", "sac"):
                add(engine, run, controller, mode, world, "success")
    result = build_report(engine, None, tmp_path / "out", "html", trace_sample=4)
    section = _section(result.html.read_text(encoding="utf-8"), "Fig. 4(e): where SAC and constant alpha differ")
    assert "<table" not in section  # no headers without rows
    assert "succeed equally often in every one of the 3 worlds (6 controller-world pairs) both rows" in section
    assert section.count("succeed equally often") == 1  # printed once, not again as a note
    assert not any("equally often" in note or "6 common worlds" in note for note in result.notes)


def test_tables_have_human_headers_with_units_and_scroll_inside_the_page(tmp_path: Path) -> None:
    engine = new_store(tmp_path)
    run = start_run(engine, "eval", "cbfsac eval --controller mpc", CONFIG, "0.1.0")
    for world, (const, sac) in enumerate([("success", "collision"), ("timeout", "success")]):
        add(engine, run, "mpc", "const", world, const)
        add(engine, run, "mpc", "sac", world, sac)
    result = build_report(engine, None, tmp_path / "out", "all", trace_sample=4)
    html = result.html.read_text(encoding="utf-8")
    tables = _parse(html)
    snake = [h for h in tables.headers if re.fullmatch(r"[a-z0-9]+(_[a-z0-9]+)+", h)]
    assert snake == [], snake
    assert {"Min clearance [m]", "Median [ms]", "Mean [s]", "SAC - const"} <= set(tables.headers)
    assert tables.wrapped and all(tables.wrapped)
    assert re.search(r"\.table-wrap\s*\{[^}]*overflow-x:\s*auto", html)
    # The CSVs keep the raw names: scripts read them.
    assert "min_clearance" in result.csvs["per_world"].read_text(encoding="utf-8").splitlines()[0]
