"""`cbfsac db` command functions, called without a CLI runner (the lead's CLI tests cover the wiring)."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from sqlalchemy import text

from cbfsac_cli.cli import db
from cbfsac_cli.errors import SchemaError
from cbfsac_cli.geometry.world import World
from cbfsac_cli.store import (
    head_revision,
    make_engine,
    open_store,
    record_episode,
    save_policy,
    save_world_set,
)
from cbfsac_cli.store import start_run as start


def _ctx(url: str) -> SimpleNamespace:
    return SimpleNamespace(obj=SimpleNamespace(db_url=url))


def test_upgrade_creates_then_reports_already_at_head(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    url = f"sqlite:///{tmp_path / 'cli.db'}"
    db.upgrade_command(_ctx(url))
    assert f"empty -> {head_revision()}" in capsys.readouterr().out
    db.upgrade_command(_ctx(url))
    assert f"already at revision {head_revision()}" in capsys.readouterr().out


def test_stats_counts_rows_and_names_world_sets_and_policy(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    url = f"sqlite:///{tmp_path / 'stats.db'}"
    engine = open_store(url, create=True)
    run = start(engine, "collect", "c", {}, "v")
    meta = {"world_set": "w", "world_id": 0, "controller": "mpc", "cbf_mode": "sac", "outcome": "success"}
    arrays = [np.zeros((4, 9)), np.zeros(4), np.zeros(4), np.zeros((4, 9)), np.zeros(4, bool)]
    arrays.append(np.zeros(4, bool))
    record_episode(engine, run, meta, arrays)
    grid = np.zeros((30, 30), np.uint8)
    save_world_set(engine, "barn", [World("barn", 0, grid, grid, np.zeros((1, 2), int))])
    save_policy(engine, b"w", None, 4, "mpc", None)
    stats = db.collect_stats(url)
    assert stats.row_counts["transitions"] == 4 and stats.row_counts["episodes"] == 1
    assert stats.world_sets == [("barn", 1)] and stats.latest_policy.version == 1
    db.stats_command(_ctx(url))
    out = capsys.readouterr().out
    assert "transitions" in out and "barn" in out and "v1" in out and head_revision() in out


def test_stats_on_a_store_not_at_head_raises_the_schema_error(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'old.db'}"
    with pytest.raises(SchemaError, match="cbfsac db upgrade"):
        db.stats_command(_ctx(url))
    engine = make_engine(url)
    db.run_upgrade(url)
    with engine.begin() as conn:
        conn.execute(text("UPDATE alembic_version SET version_num = 'abc'"))
    with pytest.raises(SchemaError, match="at revision abc"):
        db.stats_command(_ctx(url))
