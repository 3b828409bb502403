"""scripts/headline_results.py writes Table I per family between its markers, from the store, and keeps the rest."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

from cbfsac_cli.store import make_engine, record_episode, start_run, upgrade

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "headline_results.py"


def _module():  # noqa: ANN202 - the script as a module
    spec = importlib.util.spec_from_file_location("headline_results", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_tables_only_writes_each_familys_table_between_the_markers(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                                  capsys: pytest.CaptureFixture[str]) -> None:
    url = f"sqlite:///{tmp_path / 'h.db'}"
    engine = make_engine(url)
    upgrade(engine)
    run = start_run(engine, "eval", "cbfsac eval", {}, "0.1.0")
    for world_set in ("own", "dynamic"):
        for world in range(4):
            record_episode(engine, run, {
                "world_set": world_set, "world_id": world, "controller": "mpc", "cbf_mode": "const", "robot": "jackal",
                "outcome": "success" if world else "collision", "seed": world, "trial": 0, "sim_time": 10.0,
                "barn_score": 0.4 if world else 0.0, "wall_time": 1.0, "steps": 10})
    # A sweep run's episodes stay out of Table I (they are the sweep's).
    swept = start_run(engine, "eval", "cbfsac sweep", {}, "0.1.0",
                      notes=json.dumps({"sweep": {"controller": "mpc", "alphas": [3.0]}}), alpha="3.0")
    for world in range(4):
        record_episode(engine, swept, {
            "world_set": "own", "world_id": world, "controller": "mpc", "cbf_mode": "const", "robot": "jackal",
            "outcome": "collision", "seed": world, "trial": 0, "sim_time": 3.0, "barn_score": 0.0, "wall_time": 1.0,
            "steps": 3})
    out = tmp_path / "results.md"
    out.write_text("# Results\n\nkept above\n\n<!-- headline:start -->\nold\n<!-- headline:end -->\n\nkept below\n")
    monkeypatch.setattr(sys, "argv", ["headline_results.py", "--db", url, "--tables-only", "--out", str(out)])
    _module().main()
    text = out.read_text()
    assert "kept above" in text and "kept below" in text and "\nold\n" not in text
    assert "**Table I, `static:test`**" in text and "**Table I, `dynamic:test`**" in text
    assert "| MPC const alpha | 4 | 0.750 [" in text
    line = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert line["rows"]["static/MPC const alpha"]["success"] == 0.75
