"""`cbfsac report` end to end on a small synthetic store: tables against their episodes, figures, HTML,
markdown and CSV outputs, partial stores, run selection and the errors."""

from __future__ import annotations

import base64
import re
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import typer
from sqlalchemy import Engine
from typer.testing import CliRunner

from cbfsac_cli.cli.report import report_command
from cbfsac_cli.cli.state import AppState
from cbfsac_cli.errors import UsageError
from cbfsac_cli.report.build import build_report
from cbfsac_cli.report.intervals import wilson_interval
from cbfsac_cli.runtime.worlds import load_set
from cbfsac_cli.store import make_engine, record_episode, start_run, upgrade

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
CONFIG = {"robot": {"r_v": 0.333}}


def synthetic_trace(rng: np.random.Generator, mode: str, n: int = 30) -> dict[str, np.ndarray]:
    """A plausible trace: a path up the corridor, d_o dipping below r_v + 0.1, a 20 x 40 sensed map."""
    t = np.arange(n) * 0.1
    d_o = 0.8 - 0.5 * np.exp(-(((t - 1.5) / 0.4) ** 2)) + 0.01 * rng.random(n)
    alpha = np.full(n, 0.5) if mode == "const" else 0.3 + 0.2 * np.cos(t)
    occupied = np.zeros((20, 40), dtype=np.uint8)
    occupied[5:7, 10:12] = 1
    known = np.zeros((20, 40), dtype=np.uint8)
    known[:, :25] = 1
    return {
        "t": t, "x": np.full(n, -2.25) + 0.1 * np.sin(t), "y": 3.0 + 0.3 * t, "theta": np.full(n, np.pi / 2),
        "v": np.full(n, 1.0), "omega": np.zeros(n), "alpha": alpha, "h": d_o - 0.333, "d_o": d_o,
        "rho": t / t[-1], "a_nom": np.zeros(n), "omega_nom": np.zeros(n), "a_cmd": np.zeros(n),
        "omega_cmd": np.zeros(n), "clearance": d_o - 0.2, "intervened": np.zeros(n),
        "solve_ms": 0.5 + rng.random(n) * (4.0 if mode != "const" else 1.0),
        "map_occupied": occupied.ravel(), "map_known": known.ravel(), "map_shape": np.array([20, 40]),
        "map_origin": np.array([-4.6, -0.1]), "map_resolution": np.array([0.25]),
    }


def add(engine: Engine, run: int, controller: str, mode: str, world: int, outcome: str, trial: int = 0,
        score: float | None = None, robot: str = "jackal", trace: bool = True, world_set: str = "own") -> int:
    """Record one episode on world `world_set`:`world`; BARN score 0.25 on success unless given."""
    rng = np.random.default_rng(run * 1000 + world * 10 + trial)
    meta = {"world_set": world_set, "world_id": world, "controller": controller, "cbf_mode": mode, "outcome": outcome,
            "robot": robot, "seed": trial, "trial": trial, "sim_time": 20.0, "path_length": 10.0,
            "min_clearance": 0.1, "barn_score": (0.25 if outcome == "success" else 0.0) if score is None else score,
            "wall_time": 2.0 + world, "steps": 30, "solve_ms_median": 0.7, "extra": {"alpha": 0.5}}
    return record_episode(engine, run, meta, trace=synthetic_trace(rng, mode) if trace else None)


def new_store(tmp_path: Path) -> Engine:
    tmp_path.mkdir(parents=True, exist_ok=True)
    engine = make_engine(f"sqlite:///{tmp_path / 'report.db'}")
    upgrade(engine)
    return engine


@pytest.fixture
def store(tmp_path: Path) -> tuple[Engine, dict[str, int]]:
    """Run 1: MPC const and SAC on worlds 0-2 + DWA; run 2: more MPC SAC (pooled) + PD const; a collect run."""
    engine = new_store(tmp_path)
    start_run(engine, "collect", "cbfsac collect", CONFIG, "0.1.0")  # never reported
    first = start_run(engine, "eval", "cbfsac eval --controller mpc --cbf const", CONFIG, "0.1.0")
    # A command with markup characters: the HTML must show it, not interpret it.
    second = start_run(engine, "eval", "cbfsac eval --controller mpc --cbf sac --set 'a.b=<i>&'", CONFIG, "0.1.0")
    for world, (const, sac) in enumerate([("success", "success"), ("collision", "success"),
                                          ("timeout", "collision")]):
        add(engine, first, "mpc", "const", world, const)
        add(engine, first, "mpc", "sac", world, sac)
    add(engine, first, "mpc", "sac", 1, "success", trial=1, score=0.5)
    add(engine, first, "dwa", "none", 0, "collision", trace=False)
    add(engine, second, "mpc", "sac", 2, "success", trial=1)
    add(engine, second, "pd", "const", 0, "success")
    return engine, {"first": first, "second": second}


def test_table_one_numbers_come_from_the_episodes(store: tuple[Engine, dict[str, int]], tmp_path: Path) -> None:
    engine, runs = store
    result = build_report(engine, None, tmp_path / "out", "all", trace_sample=20)
    assert result.run_ids == [runs["first"], runs["second"]]
    table = result.table1.set_index("label")
    assert list(table.index) == ["MPC const alpha", "MPC SAC", "PD const alpha", "DWA"]
    sac = table.loc["MPC SAC"]
    # worlds 0 (S), 1 (S, S 0.5), 2 (C, S): 4 of 5, pooled over both runs
    assert (sac["episodes"], sac["worlds"], sac["successes"], sac["success_rate"]) == (5, 3, 4, 0.8)
    assert sac["collision_rate"] == 0.2 and sac["timeout_rate"] == 0.0
    assert (sac["ci_low"], sac["ci_high"]) == pytest.approx(wilson_interval(4, 5))
    # BARN per world first: (0.25 + (0.25 + 0.5) / 2 + (0 + 0.25) / 2) / 3, not the pooled 1.25 / 5
    assert sac["mean_barn_score"] == pytest.approx((0.25 + 0.375 + 0.125) / 3)
    assert sac["runs"] == f"{runs['first']}, {runs['second']}"
    const = table.loc["MPC const alpha"]
    assert (const["episodes"], const["success_rate"], const["paper_success_rate"]) == (3, 1 / 3, 0.78)
    assert table.loc["DWA", "collision_rate"] == 1.0
    # What is missing is said, with the command to run.
    assert any(n.startswith("missing row PD SAC: run cbfsac collect --controller pd && "
                                  "cbfsac eval --controller pd --cbf sac") for n in result.notes)
    assert not any(n.startswith("no SAC rows") for n in result.notes)


class _Collector(HTMLParser):
    """Collects the text of table cells and the src of images; fails on unbalanced tags we care about."""

    def __init__(self) -> None:
        super().__init__()
        self.cells: list[str] = []
        self.images: list[str] = []
        self.depth = {"table": 0, "section": 0, "figure": 0}
        self._in_cell = False

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        if tag in self.depth:
            self.depth[tag] += 1
        if tag == "td":
            self._in_cell = True
            self.cells.append("")
        if tag == "img":
            self.images.append(dict(attrs)["src"] or "")

    def handle_endtag(self, tag: str) -> None:
        if tag in self.depth:
            self.depth[tag] -= 1
            assert self.depth[tag] >= 0, f"</{tag}> without <{tag}>"
        if tag == "td":
            self._in_cell = False

    def handle_data(self, data: str) -> None:
        if self._in_cell:
            self.cells[-1] += data


def test_outputs_html_markdown_csv_and_figures(store: tuple[Engine, dict[str, int]], tmp_path: Path) -> None:
    engine, runs = store
    out = tmp_path / "out"
    result = build_report(engine, None, out, "all", trace_sample=20)
    assert result.html == out / "report.html" and result.markdown == out / "report.md"
    # Figures: success difference (worlds 1 and 2 differ), alpha/h, both trajectories, timings.
    assert set(result.figures) == {"success_diff", "alpha_h", "trajectory", "trajectory_const", "timings"}
    for path in result.figures.values():
        assert path.parent == out / "figures" and path.read_bytes()[:8] == PNG_MAGIC
    parser = _Collector()
    text = result.html.read_text(encoding="utf-8")
    parser.feed(text)
    parser.close()
    assert all(depth == 0 for depth in parser.depth.values())
    assert "&lt;i&gt;&amp;" in text and "<i>" not in text
    assert f"Rows pooling episodes of several runs: MPC SAC (runs {runs['first']}, {runs['second']})." in text
    for label in ("DWA", "MPC const alpha", "MPC SAC", "PD const alpha"):
        assert label in parser.cells
    assert "[0.376, 0.964]" in parser.cells  # Wilson 4 / 5, printed with 3 decimals
    assert len(parser.images) == len(result.figures)
    for src in parser.images:
        assert src.startswith("data:image/png;base64,")
        assert base64.b64decode(src.split(",", 1)[1])[:8] == PNG_MAGIC
    md = result.markdown.read_text(encoding="utf-8")
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md)
    assert sorted(links) == sorted(f"figures/{p.name}" for p in result.figures.values())
    assert all((out / link).is_file() for link in links)
    assert "| MPC SAC | 5 | 3 | 0.800 | [0.500, 1.000] | [0.376, 0.964] |" in md  # over worlds, then Wilson
    # CSVs hold the raw tables: the same numbers as the returned frame.
    assert set(result.csvs) == {"table1", "per_world", "success_diff", "wall_times", "solve_times", "alpha_sweep"}
    csv = pd.read_csv(result.csvs["table1"])
    pd.testing.assert_series_equal(csv["success_rate"], result.table1["success_rate"], check_names=False)
    assert list(csv["episodes"]) == list(result.table1["episodes"])
    diffs = pd.read_csv(result.csvs["success_diff"])
    assert list(zip(diffs["world_id"], diffs["difference"], strict=True)) == [(1, 1.0), (2, 0.5)]
    per_world = pd.read_csv(result.csvs["per_world"])
    assert len(per_world) == 3 + 3 + 1 + 1  # (row, world) pairs
    assert set(pd.read_csv(result.csvs["solve_times"])["label"]) == {"MPC const alpha", "MPC SAC", "PD const alpha"}


def test_eval_run_selection_and_html_only(store: tuple[Engine, dict[str, int]], tmp_path: Path) -> None:
    engine, runs = store
    out = tmp_path / "only-second"
    result = build_report(engine, [runs["second"]], out, "html", trace_sample=10)
    assert result.run_ids == [runs["second"]]
    assert dict(zip(result.table1["label"], result.table1["episodes"], strict=True)) == {
        "MPC SAC": 1, "PD const alpha": 1}
    assert result.markdown is None and not (out / "report.md").exists() and not (out / "figures").exists()
    assert "data:image/png;base64," in result.html.read_text(encoding="utf-8")
    with pytest.raises(UsageError, match="no such eval run"):
        build_report(engine, [999], out, "html")
    with pytest.raises(UsageError, match="--format"):
        build_report(engine, None, out, "pdf")


def test_partial_store_says_what_is_missing(tmp_path: Path) -> None:
    engine = new_store(tmp_path)
    run = start_run(engine, "eval", "cbfsac eval --controller mpc --cbf none", {}, "0.1.0")
    add(engine, run, "mpc", "none", 3, "success")
    add(engine, run, "mpc", "none", 4, "collision")
    result = build_report(engine, None, tmp_path / "out", "all")
    assert list(result.table1["label"]) == ["MPC no ZCBF"]
    assert result.notes[0] == ("no SAC rows: run cbfsac collect --controller mpc && "
                               "cbfsac eval --controller mpc --cbf sac --worlds test --trials 5")
    html = result.html.read_text(encoding="utf-8")
    assert "no SAC rows: run cbfsac collect --controller mpc &amp;&amp; cbfsac eval --controller mpc --cbf sac" in html
    assert "Fig. 4(e) needs a SAC row and a const-alpha row" in html
    assert set(result.figures) == {"timings"}  # no SAC/const episode: no alpha plots
    assert pd.read_csv(result.csvs["success_diff"]).empty


def test_world_set_missing_from_the_store_still_draws_the_sensed_map(tmp_path: Path) -> None:
    engine = new_store(tmp_path)
    run = start_run(engine, "eval", "cbfsac eval --controller pd --cbf sac --worlds barn:all", CONFIG, "0.1.0")
    add(engine, run, "pd", "sac", 7, "success", world_set="barn")
    result = build_report(engine, None, tmp_path / "out", "md", world_loader=lambda name: load_set(name, engine))
    assert result.figures["trajectory"].read_bytes()[:8] == PNG_MAGIC
    assert any("world set 'barn' could not be loaded" in note for note in result.notes)
    assert any(n == "no const-alpha episode with a trace on world barn:7 to compare with" for n in result.notes)
    assert result.html is None and "no SAC rows" not in " ".join(result.notes)


def test_const_alpha_example_when_no_sac_episode_exists(tmp_path: Path) -> None:
    engine = new_store(tmp_path)
    run = start_run(engine, "eval", "cbfsac eval --controller pd --cbf const", {"robot": {"r_v": 0.5}}, "0.1.0")
    add(engine, run, "pd", "const", 0, "collision", trace=False)
    add(engine, run, "pd", "const", 1, "success")
    result = build_report(engine, None, tmp_path / "out", "md")
    assert "no SAC episode with a stored trace: the example episode is a const-alpha one" in result.notes
    md = result.markdown.read_text(encoding="utf-8")
    assert "r_v = 0.500 m" in md  # taken from the run's config, not the default
    assert {"alpha_h", "trajectory"} <= set(result.figures) and "trajectory_const" not in result.figures


def _cli(db_url: str) -> typer.Typer:
    """A tiny app with the report command, as cli/main.py registers it."""
    app = typer.Typer()

    @app.callback()
    def options(ctx: typer.Context) -> None:
        ctx.obj = AppState(db_url=db_url)

    app.command("report")(report_command)
    return app


def test_cli_prints_table_one_and_errors_without_eval_runs(store: tuple[Engine, dict[str, int]],
                                                           tmp_path: Path) -> None:
    engine, runs = store
    url = str(engine.url)
    out = tmp_path / "cli-out"
    result = CliRunner().invoke(_cli(url), ["report", "--eval-run", str(runs["first"]), "--out", str(out),
                                            "--format", "md"])
    assert result.exit_code == 0, result.output
    assert "MPC SAC" in result.output and "0.98" in result.output  # our row with the paper's figure
    assert (out / "report.md").is_file() and not (out / "report.html").exists()
    empty = new_store(tmp_path / "empty")
    start_run(empty, "collect", "cbfsac collect", {}, "0.1.0")
    failed = CliRunner().invoke(_cli(str(empty.url)), ["report", "--out", str(out)])
    assert isinstance(failed.exception, UsageError) and failed.exception.exit_code == 2
    assert "no eval runs" in str(failed.exception)


def test_the_page_says_where_it_came_from(store: tuple[Engine, dict[str, int]], tmp_path: Path) -> None:
    engine, runs = store
    start = start_run(engine, "eval", "cbfsac --set zcbf.mpc.alpha_const=2 eval --controller mpc",
                      {"robot": {"r_v": 0.333}, "zcbf": {"mpc": {"alpha_const": 2.0}}}, "0.1.0")
    add(engine, start, "mpc", "const", 9, "success", trace=False)
    md = build_report(engine, None, tmp_path / "out", "md", trace_sample=5).markdown.read_text(encoding="utf-8")
    assert f"Store: {engine.url.render_as_string(hide_password=True)}." in md
    assert "Made by cbfsac " in md and "the runs were recorded by cbfsac 0.1.0" in md
    assert f"run {start}: default.toml with zcbf.mpc.alpha_const=2.0" in md  # what differs from the defaults
    assert "configs/default.toml" in md  # the fixture's runs: r_v as default.toml has it
    assert "SAC policy versions: MPC SAC: none recorded" in md
