"""The workers' fork server ends with the command that started it, even by kill -9 while it still imports torch
(it outlived its parent by 5-7 s there, its imports holding it)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the kernel's parent-death signal")

_PARENT = """
import time
from multiprocessing import forkserver
from cbfsac_cli.runtime.execution.worker_start import prepare_workers
prepare_workers()
print(forkserver._forkserver._forkserver_pid, flush=True)
time.sleep(60)
"""


def _running(pid: int) -> bool:
    """The process exists and is not a zombie (one killed and not yet reaped by its new parent)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, IndexError):
        return False
    return state not in ("Z", "X")


def test_a_killed_command_takes_its_fork_server_with_it_during_the_imports() -> None:
    parent = subprocess.Popen([sys.executable, "-c", _PARENT], stdout=subprocess.PIPE, text=True,
                              cwd=Path(__file__).resolve().parents[2])
    try:
        server = int(parent.stdout.readline())
        assert _running(server)
        os.kill(parent.pid, signal.SIGKILL)  # at once: the server is still importing torch
        parent.wait(timeout=10)
        deadline = time.monotonic() + 1.5
        while _running(server) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _running(server), "the fork server outlived its killed parent"
    finally:
        parent.kill()
        parent.wait(timeout=10)
