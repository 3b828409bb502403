"""Inputs a newcomer gets wrong, each answered in one line with a non-zero exit (no traceback, nothing created
or started): a two-slash SQLite URL, a non-finite config value, output paths that cannot be written, a global
option after the command, --resume with nothing to resume; and --workers beyond the machine's CPUs is capped
with a word."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cbfsac_cli.cli.main import app
from cbfsac_cli.cli.state import ExecutorName, executor_spec
from cbfsac_cli.config import load_config
from cbfsac_cli.runtime.learning import learner
from cbfsac_cli.store import open_store, save_policy

runner = CliRunner()


def _one_line(args: list[str], code: int = 2) -> str:
    result = runner.invoke(app, args)
    lines = result.output.strip().splitlines()
    assert result.exit_code == code, result.output
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in result.output, result.output
    return lines[0]


def test_a_sqlite_url_with_two_slashes_is_one_line(tmp_path: Path) -> None:
    line = _one_line(["--db", "sqlite://x.db", "db", "stats"])
    assert "sqlite://x.db is not valid" in line and "three slashes" in line


@pytest.mark.parametrize("value", ["inf", "-inf", "nan"])
def test_a_non_finite_config_value_is_refused_before_anything_runs(value: str) -> None:
    line = _one_line(["--set", f"zcbf.mpc.alpha_const={value}", "config", "show"])
    assert "zcbf.mpc.alpha_const" in line and "finite" in line


def test_outputs_that_cannot_be_written_are_one_line(tmp_path: Path) -> None:
    a_file = tmp_path / "afile"
    a_file.write_text("keep me")
    assert "is a file, not a directory" in _one_line(["--db", f"sqlite:///{tmp_path / 's.db'}", "report", "--out",
                                                      str(a_file)])
    assert "does not exist" in _one_line(["worlds", "show", "7", "--png", str(tmp_path / "nodir" / "w.png")])
    assert "is not a directory" in _one_line(["worlds", "show", "7", "--png", str(a_file / "w.png")])
    assert "is a directory" in _one_line(["worlds", "show", "7", "--png", str(tmp_path)])
    assert a_file.read_text() == "keep me" and not (tmp_path / "nodir").exists()


def test_policy_export_refuses_a_missing_directory_instead_of_creating_it(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'p.db'}"
    save_policy(open_store(url, create=True), learner.new_agent(load_config(), "mpc", seed=0).state_dict_bytes(),
                None, 0, "mpc", None)
    line = _one_line(["--db", url, "policy", "export", "latest", "--out", str(tmp_path / "nodir" / "a.pt2")])
    assert "does not exist" in line and not (tmp_path / "nodir").exists()
    if os.geteuid() != 0:  # root writes anywhere
        locked = tmp_path / "locked"
        locked.mkdir(mode=0o500)
        assert "not writable" in _one_line(["--db", url, "policy", "export", "latest", "--out",
                                            str(locked / "a.pt2")])


@pytest.mark.parametrize("option", [["--db", "sqlite:///x.db"], ["--set", "a.b=1"], ["--config", "x.toml"]])
def test_a_global_option_after_the_command_says_where_it_goes(option: list[str]) -> None:
    line = _one_line(["eval", *option, "--controller", "pd"])
    assert f"{option[0]} is an option of cbfsac itself: put it before the command" in line


def test_resume_with_nothing_to_resume_starts_nothing(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'r.db'}"
    line = _one_line(["--db", url, "eval", "--controller", "pd", "--cbf", "const", "--worlds", "own:0", "--resume"])
    assert "--resume: no eval run in this store matches" in line
    from cbfsac_cli.store import list_runs

    assert list_runs(open_store(url, create=True), kind="eval") == []


def test_workers_beyond_the_cpus_are_capped_with_a_word(capsys: pytest.CaptureFixture[str]) -> None:
    cpus = os.cpu_count() or 1
    spec = executor_spec(ExecutorName.local, 999, None)
    assert spec.workers == cpus
    assert f"--workers 999: this machine has {cpus} CPUs" in capsys.readouterr().err
