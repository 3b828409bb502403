"""The README's examples against the real command line: every `cbfsac ...` line of its code blocks names commands
and options that exist, with values they accept (parsed by the CLI itself, nothing run), and the examples that
need no store or episodes run and print what the README shows."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from cbfsac_cli.cli.main import app

README = Path(__file__).resolve().parents[2] / "README.md"
#: A command line in a code block: "$ cbfsac ...", "host-a$ cbfsac ..." or "$ COLUMNS=120 cbfsac ...",
#: continued over lines ending in "\".
_PROMPT = re.compile(r"^(?:[\w-]+)?\$ (?:[A-Z_]+=\S+ )*(cbfsac .*)$")


def readme_commands() -> list[str]:
    """Every cbfsac command line of the README's code blocks, continuations joined, comments and `&& ...` cut."""
    lines, out, inside, pending = README.read_text(encoding="utf-8").splitlines(), [], False, ""
    for line in lines:
        if line.startswith("```"):
            inside = not inside
            continue
        if not inside:
            continue
        match = _PROMPT.match(line.strip()) if not pending else None
        text = pending + " " + line.strip() if pending else (match.group(1) if match else None)
        if text is None:
            continue
        if text.endswith("\\"):
            pending = text[:-1].strip()
            continue
        pending = ""
        text = text.split(" && ")[0]
        out.append(re.sub(r"\s+#.*$", "", text).strip())
    return out


def _parse(args: list[str]) -> list[str]:
    """Parse args as `cbfsac` would, down to the command's own options, without running anything; the command
    path (e.g. ["db", "stats"])."""
    group = typer.main.get_command(app)
    ctx = group.make_context("cbfsac", list(args), resilient_parsing=False)
    path: list[str] = []
    while isinstance(ctx.command, typer.core.TyperGroup):
        # the group's own parse leaves the subcommand and its arguments (Click keeps the name apart)
        remaining = [*ctx._protected_args, *ctx.args]
        if not remaining and ctx.command.invoke_without_command:  # `cbfsac runs`: the group lists by itself
            break
        name, command, rest = ctx.command.resolve_command(ctx, remaining)
        path.append(name)
        ctx = command.make_context(name, rest, parent=ctx)
    return path


COMMANDS = readme_commands()


def test_the_readme_has_an_example_of_every_command() -> None:
    used = {_parse(shlex.split(c)[1:])[0] for c in COMMANDS}
    for command in ("db", "worlds", "eval", "sweep", "compare", "report", "collect", "train", "policy", "config",
                    "runs"):
        assert command in used, f"no README example of `cbfsac {command}`"


@pytest.mark.parametrize("line", COMMANDS)
def test_each_readme_example_parses_with_the_real_cli(line: str) -> None:
    _parse(shlex.split(line)[1:])


@pytest.mark.parametrize(("line", "expected"), [
    ("cbfsac worlds list test", "50 worlds of set 'own', family static (test)"),
    ("cbfsac --config ideal --set sac.lr=0.001 config show", "sac.lr"),
])
def test_the_examples_that_need_no_store_run_as_shown(line: str, expected: str) -> None:
    assert line in COMMANDS or any(c.startswith(line) for c in COMMANDS)
    result = CliRunner().invoke(app, shlex.split(line)[1:])
    assert result.exit_code == 0, result.output
    assert expected in result.output
    assert expected.split(",")[0] in README.read_text(encoding="utf-8")  # what the README shows it printing


def test_the_misspelt_key_example_fails_as_the_readme_says() -> None:
    result = CliRunner().invoke(app, ["--set", "sac.gama=0.9", "config", "show"])
    assert result.exit_code == 2 and "sac.gama" in result.output
    assert "sac.gama" in README.read_text(encoding="utf-8")
