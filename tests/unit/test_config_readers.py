"""Only runtime/params.py reads the resolved Config's sections: every other module passes the Config on, so a
parameter's wiring has one home (and the config's own modules, and `cbfsac config`, which prints it)."""

from __future__ import annotations

import ast
from pathlib import Path

from cbfsac_cli.config import Config

PACKAGE = Path(__file__).resolve().parents[2] / "cbfsac_cli"
READERS = {"runtime/params.py", "config.py", "config_sections.py"}
SECTIONS = frozenset(Config.model_fields)


def _section_reads(tree: ast.AST) -> list[tuple[int, str]]:
    """(line, text) of each `cfg.<section>` / `config.<section>` / `self.cfg.<section>` in the module."""
    found = []
    for node in ast.walk(tree):
        if not (isinstance(node, ast.Attribute) and node.attr in SECTIONS):
            continue
        owner = node.value
        name = owner.id if isinstance(owner, ast.Name) else owner.attr if isinstance(owner, ast.Attribute) else ""
        if name in ("cfg", "config"):
            found.append((node.lineno, ast.unparse(node)))
    return found


def test_only_runtime_params_reads_config_sections() -> None:
    readers = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE).as_posix()
        if rel in READERS or rel.startswith("resources/"):
            continue
        reads = _section_reads(ast.parse(path.read_text()))
        if reads:
            readers[rel] = reads
    assert readers == {}, f"read the config through runtime.params, not directly: {readers}"


def test_the_check_sees_a_section_read() -> None:
    assert _section_reads(ast.parse("def f(cfg):\n    return cfg.robot.v_max\n")) == [(2, "cfg.robot")]
    assert _section_reads(ast.parse("def f(cfg):\n    return cfg.to_json()\n")) == []
