"""Start-up time of the command line: what a user waits for before `--help` answers.

Times, as fresh subprocesses (median of --runs each, after one untimed warm-up that fills the OS file cache):
`cbfsac --help`, `cbfsac eval --help` and `python -c "import cbfsac_cli.cli.main"`. The console script next to
this interpreter is used when installed, else `python -m cbfsac_cli` (the same entry point).

Run: .venv/bin/python bench/cli_startup.py [--runs 5]. Ends with one JSON line (seconds). Timings on a shared
machine are noisy: compare runs taken under the same load.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path


def _cbfsac() -> list[str]:
    """The `cbfsac` console script of this interpreter's environment, or its module form."""
    script = Path(sys.executable).with_name("cbfsac")
    return [str(script)] if script.is_file() else [sys.executable, "-m", "cbfsac_cli"]


def _median_seconds(cmd: list[str], runs: int) -> float:
    """Median wall time of `cmd` over `runs` runs; a failing command stops the bench."""
    subprocess.run(cmd, capture_output=True, check=True)  # warm-up: file cache, .pyc files
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        subprocess.run(cmd, capture_output=True, check=True)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5, help="timed runs per command (the median is reported)")
    args = parser.parse_args()
    commands = {
        "help_s": [*_cbfsac(), "--help"],
        "eval_help_s": [*_cbfsac(), "eval", "--help"],
        "import_main_s": [sys.executable, "-c", "import cbfsac_cli.cli.main"],
        "python_bare_s": [sys.executable, "-c", "pass"],  # the interpreter's own start, for reference
    }
    figures: dict[str, float] = {}
    for name, cmd in commands.items():
        figures[name] = round(_median_seconds(cmd, args.runs), 3)
        shown = " ".join([Path(cmd[0]).name, *cmd[1:]])
        print(f"{name:14s} {figures[name]:6.3f} s   ({shown})")
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
