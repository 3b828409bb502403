"""`cbfsac --help` and `cbfsac config show` through Typer's CliRunner."""

from __future__ import annotations

import json
from pathlib import Path

import typer
from typer.testing import CliRunner

from cbfsac_cli.cli.main import app

runner = CliRunner()


def test_help_explains_the_tool_and_global_options() -> None:
    result = runner.invoke(app, ["--help"])
    assert result.exit_code == 0
    for word in ("ZCBF", "Soft Actor-Critic", "--db", "--config", "--set", "config"):
        assert word in result.output


def test_config_show_json_is_the_resolved_config() -> None:
    result = runner.invoke(app, ["--set", "sac.lr=0.001", "config", "show", "--json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    assert data["sac"]["lr"] == 0.001 and data["robot"]["r_v"] == 0.333


def test_config_show_table() -> None:
    result = runner.invoke(app, ["config", "show"])
    assert result.exit_code == 0
    assert "zcbf.mpc.alpha_max" in result.output


def test_bad_override_is_one_line_exit_2_no_traceback() -> None:
    result = runner.invoke(app, ["--set", "sac.gama=0.9", "config", "show"])
    assert result.exit_code == 2
    assert result.stderr.strip() == "error: --set sac.gama=0.9: unknown key 'sac.gama' (did you mean 'gamma'?)"
    assert "Traceback" not in result.output


def test_bad_file_value_names_file(tmp_path: Path) -> None:
    bad = tmp_path / "over.toml"
    bad.write_text("[rates]\ncontrol_hz = -1.0\n")
    result = runner.invoke(app, ["--config", str(bad), "config", "show"])
    assert result.exit_code == 2
    line = result.stderr.strip()
    assert str(bad) in line and "rates.control_hz" in line and "greater than 0" in line
    assert len(line.splitlines()) == 1


def test_db_url_from_environment(monkeypatch) -> None:
    from cbfsac_cli.cli import main as main_mod

    seen = {}

    @main_mod.app.command("_probe", hidden=True)
    def _probe(ctx: typer.Context) -> None:
        seen["url"] = ctx.obj.db_url

    try:
        result = runner.invoke(app, ["_probe"], env={"CBFSAC_DB": "sqlite:////tmp/x.db"})
        assert result.exit_code == 0, result.output
        assert seen["url"] == "sqlite:////tmp/x.db"
    finally:
        main_mod.app.registered_commands.pop()
