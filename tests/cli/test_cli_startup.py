"""`cbfsac --help` answers at once: the CLI's modules import their heavy dependencies only inside the commands.

Each check runs in a fresh interpreter (this test process has imported everything already). No timing is
asserted (a shared machine makes timings noisy; `bench/cli_startup.py` measures them): what is asserted is which
modules a start-up loads, which is what the time is made of.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

#: Modules that cost 0.1-1 s each to import and that no `--help` needs.
HEAVY = ("sqlalchemy", "pandas", "matplotlib", "scipy", "torch", "pybullet", "alembic", "cvxpy", "pydantic",
         "numpy", "skimage")

#: Every command's help, as a user would ask for it.
HELP_COMMANDS = (
    ["--help"], ["eval", "--help"], ["sweep", "--help"], ["collect", "--help"], ["train", "--help"],
    ["report", "--help"], ["config", "show", "--help"], ["policy", "list", "--help"], ["policy", "export", "--help"],
    ["db", "upgrade", "--help"], ["db", "stats", "--help"], ["db", "stamp", "--help"], ["db", "prune", "--help"],
    ["worlds", "list", "--help"], ["worlds", "show", "--help"], ["worlds", "import-barn", "--help"],
)


def _loaded_heavy(code: str) -> list[str]:
    """Run `code` in a fresh interpreter; the HEAVY modules (top-level names) loaded when it ends."""
    probe = textwrap.dedent(code) + textwrap.dedent(f"""
        import json, sys
        print(json.dumps(sorted({{m.split(".")[0] for m in sys.modules}} & set({list(HEAVY)!r}))))
    """)
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_importing_the_cli_loads_no_heavy_module() -> None:
    assert _loaded_heavy("import cbfsac_cli.cli.main") == []


def test_every_help_loads_no_heavy_module() -> None:
    code = f"""
        import contextlib, io
        from cbfsac_cli.cli.main import app
        for args in {[list(c) for c in HELP_COMMANDS]!r}:
            out = io.StringIO()
            with contextlib.redirect_stdout(out):
                try:
                    app(args, prog_name="cbfsac")
                except SystemExit as exc:
                    assert exc.code == 0, (args, exc.code)
            assert "Usage: cbfsac" in out.getvalue(), (args, out.getvalue()[:200])
    """
    # pydantic aside: Typer 0.29 itself coerces the global options' values (--db...) with pydantic as soon as a
    # subcommand follows, before that subcommand's --help is answered. That is the framework's cost, not ours.
    assert [m for m in _loaded_heavy(code) if m != "pydantic"] == []


def test_the_console_script_entry_point_helps_without_heavy_modules() -> None:
    code = """
        import contextlib, io, sys
        sys.argv = ["cbfsac", "--help"]
        from cbfsac_cli.cli.launch import main
        with contextlib.redirect_stdout(io.StringIO()):
            try:
                main()
            except SystemExit as exc:
                assert exc.code == 0, exc.code
    """
    assert _loaded_heavy(code) == []
