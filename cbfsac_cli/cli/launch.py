"""The `cbfsac` console script: starts the episode workers' fork server before the CLI imports itself.

A command that will run several workers (`--workers N`, N > 1) has its workers' imports (torch, PyBullet, the
episode code: about 2.5 s) run on the other core while this process imports what the command needs (the CLI
itself takes about 0.2 s; the store, worlds and report code follow inside the command), instead of after it.
The real parsing is Typer's; this only peeks at argv, and a malformed value is left to Typer.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

#: Commands that run episodes in worker processes.
POOL_COMMANDS = frozenset({"collect", "eval", "sweep"})


def requested_workers(argv: Sequence[str]) -> int:
    """The --workers value in argv (1 when absent or not a number)."""
    for i, arg in enumerate(argv):
        value = arg.split("=", 1)[1] if arg.startswith("--workers=") else (
            argv[i + 1] if arg == "--workers" and i + 1 < len(argv) else None)
        if value is not None:
            try:
                return int(value)
            except ValueError:
                return 1
    return 1


def main() -> None:
    """Entry point of `cbfsac` and `python -m cbfsac_cli`. A Ctrl-C before the CLI has imported itself (its
    own handler is in cli.main) ends in the same one line, not a traceback from inside an import."""
    try:
        argv = sys.argv[1:]
        if POOL_COMMANDS.intersection(argv) and requested_workers(argv) > 1:
            from cbfsac_cli.runtime.execution.worker_start import prepare_workers

            prepare_workers()
        from cbfsac_cli.cli.main import main as cli_main
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        sys.exit(130)
    cli_main()
