"""The console script's launcher: it peeks at --workers to start the workers' fork server early and otherwise
leaves the command line to Typer."""

from __future__ import annotations

import subprocess
import sys

import pytest

from cbfsac_cli.cli.launch import requested_workers


@pytest.mark.parametrize(("argv", "expected"), [
    (["eval", "--workers", "2"], 2),
    (["collect", "--workers=3", "--controller", "pd"], 3),
    (["sweep", "--workers"], 1),  # no value: Typer reports it
    (["eval", "--workers", "two"], 1),  # not a number: Typer reports it
    (["report"], 1),
])
def test_requested_workers_reads_the_option_as_typer_will(argv: list[str], expected: int) -> None:
    assert requested_workers(argv) == expected


def test_python_dash_m_runs_the_cli_and_a_bad_workers_value_is_typers_error() -> None:
    out = subprocess.run([sys.executable, "-m", "cbfsac_cli", "--help"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and "collect" in out.stdout
    bad = subprocess.run([sys.executable, "-m", "cbfsac_cli", "eval", "--workers", "two"], capture_output=True,
                         text=True, timeout=120)
    assert bad.returncode == 2 and "Traceback" not in bad.stderr and "--workers" in bad.stderr
