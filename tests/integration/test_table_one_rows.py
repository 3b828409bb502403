"""runtime.execution.evaluate.table_one: the rows of `cbfsac eval --matrix` (the paper's Table I), defined
beside eval."""

from __future__ import annotations

from pathlib import Path

from cbfsac_cli.config import load_config
from cbfsac_cli.errors import UsageError
from cbfsac_cli.runtime.execution import evaluate
from cbfsac_cli.runtime.learning import learner
from cbfsac_cli.store import open_store, save_policy

JACKAL_ROWS = ["MPC no ZCBF", "MPC const alpha", "MPC schedule"]
PD_ROWS = ["PD no ZCBF", "PD const alpha", "PD schedule"]


def test_the_rows_in_the_order_they_run() -> None:
    rows = evaluate.table_one_rows({"mpc": 3, "pd": 4})
    assert [r.label for r in rows] == [*JACKAL_ROWS, "MPC SAC", "MPC SAC (spot)", *PD_ROWS, "PD SAC", "DWA"]
    assert [(r.policy_version, r.robot) for r in rows if r.cbf == "sac"] == [(3, "jackal"), (3, "spot"),
                                                                            (4, "jackal")]
    assert all(type(r.controller) is str and type(r.cbf) is str for r in rows)  # they go into run signatures
    assert [r.label for r in evaluate.table_one_rows({})] == [*JACKAL_ROWS, *PD_ROWS, "DWA"]


def test_a_controller_without_a_policy_loses_only_its_sac_rows(tmp_path: Path) -> None:
    engine = open_store(f"sqlite:///{tmp_path / 'matrix.db'}", create=True)
    blob = learner.new_agent(load_config(), "pd", seed=0).state_dict_bytes()
    version = save_policy(engine, blob, None, 0, "pd", None)
    skipped: list[tuple[str, Exception]] = []
    rows, blobs = evaluate.table_one(engine, on_skip=lambda ctrl, exc: skipped.append((ctrl, exc)))
    assert [r.label for r in rows] == [*JACKAL_ROWS, *PD_ROWS, "PD SAC", "DWA"] and blobs == {version: blob}
    ((ctrl, exc),) = skipped
    assert ctrl == "mpc" and isinstance(exc, UsageError)
    assert str(exc) == "the store holds no mpc policy yet: train one with `cbfsac collect --controller mpc`"
