"""`cbfsac worlds list/show/import-barn` with the val split and the world families, through Typer's CliRunner."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cbfsac_cli.cli.main import app

runner = CliRunner()


def test_list_dynamic_val_json() -> None:
    result = runner.invoke(app, ["worlds", "list", "dynamic:val", "--json"])
    assert result.exit_code == 0, result.output
    rows = json.loads(result.output)
    assert len(rows) == 50 and all(r["set"] == "dynamic" and r["family"] == "dynamic" for r in rows)
    assert all(r["split"] == "val" for r in rows)
    plain = json.loads(runner.invoke(app, ["worlds", "list", "val", "--json"]).output)
    assert [r["id"] for r in plain] == [r["id"] for r in rows]
    assert all(r["set"] == "own" and r["family"] == "static" for r in plain)


def test_list_table_counts_splits_and_names_families() -> None:
    result = runner.invoke(app, ["worlds", "list"])
    assert result.exit_code == 0, result.output
    out = " ".join(result.output.split())
    assert "300 worlds of set 'own', family static" in out
    assert "splits: train 40, val 50, test 50, none 160" in out and "families: static" in out and "dynamic" in out
    dynamic = " ".join(runner.invoke(app, ["worlds", "list", "dynamic:0-4"]).output.split())
    assert "5 worlds of set 'dynamic', family dynamic" in dynamic


def test_show_a_dynamic_world() -> None:
    result = runner.invoke(app, ["worlds", "show", "dynamic:12"])
    assert result.exit_code == 0, result.output
    assert "dynamic:12" in result.output and "family dynamic" in result.output


@pytest.mark.parametrize(("spec", "message"), [
    ("dynamic:vall", "did you mean 'val'"), ("vall", "did you mean 'val'"), ("static:999", "unknown world id(s) 999"),
])
def test_family_spec_errors_are_one_line_exit_2(spec: str, message: str) -> None:
    result = runner.invoke(app, ["worlds", "list", spec])
    assert result.exit_code == 2
    assert message in result.stderr and len(result.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("name", ["own", "static", "dynamic"])
def test_import_refuses_the_project_set_names(tmp_path: Path, name: str) -> None:
    (tmp_path / "barn" / "grid_files").mkdir(parents=True)
    result = runner.invoke(app, ["--db", f"sqlite:///{tmp_path / 's.db'}", "worlds", "import-barn",
                                 str(tmp_path / "barn"), "--name", name])
    assert result.exit_code == 2 and "the project's own worlds" in result.stderr
