"""`--gui` is refused in a second, with the reason, where no X server can be reached (PyBullet hangs there)."""

from __future__ import annotations

import socket
import sys
from pathlib import Path

import pytest

from cbfsac_cli.sim.display import display_problem

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="X displays are a Linux matter here")


def test_no_display_variable_names_it_and_the_way_out() -> None:
    problem = display_problem({})
    assert problem is not None and "DISPLAY is not set" in problem and "xvfb-run" in problem


def test_a_malformed_display_name_is_named() -> None:
    assert "not an X display name" in display_problem({"DISPLAY": "nonsense"})


def test_an_absent_server_is_reported_not_waited_for(tmp_path: Path) -> None:
    problem = display_problem({"DISPLAY": f"{tmp_path}/X:0"})  # no socket there
    assert problem is not None and "cannot connect to the X server" in problem


def test_a_listening_server_passes(tmp_path: Path) -> None:
    path = tmp_path / "X"
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as server:
        server.bind(str(path))
        server.listen(1)
        assert display_problem({"DISPLAY": f"{path}:0"}) is None
