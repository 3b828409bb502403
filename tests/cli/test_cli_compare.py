"""`cbfsac compare RUN_A RUN_B` through Typer's CliRunner: pairs by (world, trial, seed), partial overlap, none,
and a run that holds several rows."""

from __future__ import annotations

import json
from pathlib import Path

from typer.testing import CliRunner

from cbfsac_cli.cli.main import app
from cbfsac_cli.store import make_engine, record_episode, start_run, upgrade

runner = CliRunner()


def _store(tmp_path: Path) -> str:
    """Run 1: MPC const on worlds 0-5, trials 0-1; run 2: MPC SAC on worlds 2-7 (4 worlds in common), faster,
    failing world 3; run 3: worlds 20-21 only; run 4: two rows (PD none and PD const)."""
    url = f"sqlite:///{tmp_path / 'cmp.db'}"
    engine = make_engine(url)
    upgrade(engine)

    def add(run: int, controller: str, mode: str, world: int, trial: int, outcome: str, time: float) -> None:
        record_episode(engine, run, {
            "world_set": "own", "world_id": world, "controller": controller, "cbf_mode": mode, "outcome": outcome,
            "robot": "jackal", "seed": 100 * world + trial, "trial": trial, "sim_time": time, "path_length": 10.0,
            "min_clearance": 0.1, "barn_score": 0.4 if outcome == "success" else 0.0, "wall_time": 1.0, "steps": 30})

    runs = [start_run(engine, "eval", f"cbfsac eval {k}", {}, "0.1.0") for k in range(4)]
    for trial in (0, 1):
        for world in range(6):
            add(runs[0], "mpc", "const", world, trial, "success", 20.0)
        for world in range(2, 8):
            add(runs[1], "mpc", "sac", world, trial, "collision" if world == 3 else "success", 15.0)
        for world in (20, 21):
            add(runs[2], "mpc", "sac", world, trial, "success", 15.0)
        add(runs[3], "pd", "none", 0, trial, "collision", 5.0)
        add(runs[3], "pd", "const", 0, trial, "success", 25.0)
    return url


def test_compare_pairs_the_common_episodes_of_partly_overlapping_runs(tmp_path: Path) -> None:
    url = _store(tmp_path)
    result = runner.invoke(app, ["--db", url, "compare", "1", "2", "--json"])
    assert result.exit_code == 0, result.output
    got = json.loads(result.output)
    assert got["pairs"] == 8 and got["worlds"] == 4  # worlds 2-5 x 2 trials
    assert got["a"]["row"] == "MPC const alpha" and got["b"]["row"] == "MPC SAC"
    assert got["success"]["a"] == 1.0 and got["success"]["b"] == 0.75
    assert got["success"]["difference"] == -0.25 and got["collision"]["difference"] == 0.25
    assert got["a_only"] == 2 and got["b_only"] == 0 and got["both_fail"] == 0 and got["both_succeed"] == 6
    assert got["time_ratio"] == 0.75  # 15 s against 20 s on the 6 common successes
    low, high = got["success"]["interval"]
    assert low <= -0.25 <= high and low < high  # one failing world of four: resamples differ
    table = runner.invoke(app, ["--db", url, "compare", "1", "2"])
    assert table.exit_code == 0 and "8 common (world, trial, seed) pairs in 4" in " ".join(table.output.split())


def test_compare_refuses_runs_with_no_common_pair_in_one_line(tmp_path: Path) -> None:
    result = runner.invoke(app, ["--db", _store(tmp_path), "compare", "1", "3"])
    assert result.exit_code == 2
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and "no common (world, trial, seed) pair" in lines[0]


def test_compare_asks_which_row_of_a_run_that_holds_several(tmp_path: Path) -> None:
    url = _store(tmp_path)
    result = runner.invoke(app, ["--db", url, "compare", "4", "1"])
    assert result.exit_code == 2 and "4:pd/none, 4:pd/const" in result.output
    picked = runner.invoke(app, ["--db", url, "compare", "4:pd/none", "4:pd/const", "--json"])
    assert picked.exit_code == 0, picked.output
    got = json.loads(picked.output)
    assert got["pairs"] == 2 and got["b_only"] == 2 and got["success"]["difference"] == 1.0
    for bad in ("x", "4:pd", "9"):
        wrong = runner.invoke(app, ["--db", url, "compare", bad, "1"])
        assert wrong.exit_code == 2 and len(wrong.output.strip().splitlines()) == 1, wrong.output
