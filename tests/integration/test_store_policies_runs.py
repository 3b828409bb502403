"""Policy versions and runs."""

from __future__ import annotations

from datetime import UTC, datetime
from pathlib import Path

import pytest
from sqlalchemy import Engine

from cbfsac_cli.errors import UsageError
from cbfsac_cli.store import (
    end_run,
    find_run,
    latest_policy,
    list_policies,
    list_runs,
    load_policy,
    open_store,
    save_policy,
    start_run,
)


@pytest.fixture
def engine(tmp_path: Path) -> Engine:
    return open_store(f"sqlite:///{tmp_path / 'policies.db'}", create=True)


def test_policies_get_increasing_versions_and_load_latest(engine: Engine) -> None:
    run = start_run(engine, "train", "cbfsac train", {}, "0.1.0")
    first = save_policy(engine, b"\x00weights-1", None, 5000, "mpc", {"qf1_loss": 0.5}, run_id=run)
    second = save_policy(engine, b"\x00weights-2", first, 10000, "mpc", None)
    third = save_policy(engine, b"pd-weights", None, 800, "pd", {"nan": float("nan")})
    assert (first, second, third) == (1, 2, 3)
    version, blob, meta = load_policy(engine, "latest")
    assert (version, blob) == (3, b"pd-weights") and meta.metrics == {"nan": None}
    version, blob, meta = load_policy(engine, "latest", controller="mpc")
    assert (version, blob, meta.parent_version, meta.transitions_seen) == (2, b"\x00weights-2", 1, 10000)
    version, blob, meta = load_policy(engine, 1)
    assert (blob, meta.metrics, meta.run_id) == (b"\x00weights-1", {"qf1_loss": 0.5}, run)
    assert meta.controller == "mpc"
    assert meta.created_at.tzinfo is not None and meta.created_at <= datetime.now(UTC)
    assert [p.version for p in list_policies(engine)] == [1, 2, 3]
    assert latest_policy(engine).version == 3


def test_missing_policies_are_usage_errors(engine: Engine) -> None:
    with pytest.raises(UsageError, match="cbfsac train"):
        load_policy(engine, "latest")
    save_policy(engine, b"w", None, 1, "mpc", None)
    with pytest.raises(UsageError, match="no policy 7"):
        load_policy(engine, 7)
    with pytest.raises(UsageError, match="for controller 'dwa'"):
        load_policy(engine, "latest", controller="dwa")
    with pytest.raises(UsageError, match="parent policy version 9"):
        save_policy(engine, b"w", 9, 1, "mpc", None)
    assert latest_policy(engine).version == 1


def test_runs_start_end_and_find(engine: Engine) -> None:
    command = "cbfsac collect --episodes-per-world 5"
    collect = start_run(engine, "collect", command, {"sac": {"lr": 3e-4}}, "0.1.0")
    evaluate = start_run(engine, "eval", "cbfsac eval", '{"trials": 5}', "0.1.0")
    running = find_run(engine, collect)
    assert running is not None and running.status == "running" and running.ended_at is None
    assert running.config == {"sac": {"lr": 3e-4}} and running.kind == "collect"
    end_run(engine, collect, "interrupted", notes="SIGINT at episode 12")
    finished = find_run(engine, collect)
    assert finished.status == "interrupted" and finished.notes == "SIGINT at episode 12"
    assert finished.ended_at >= finished.started_at
    assert find_run(engine, kind="eval").config == {"trials": 5}
    assert find_run(engine).id == evaluate
    assert find_run(engine, kind="collect", status="running") is None
    assert find_run(engine, 99) is None
    assert [r.id for r in list_runs(engine)] == [collect, evaluate]
    with pytest.raises(UsageError, match="run 99 does not exist"):
        end_run(engine, 99)
    with pytest.raises(ValueError, match="status"):
        end_run(engine, collect, "exploded")
