"""`cbfsac db prune`: old policy weights and old transitions go, metadata and the newest stay, bytes are freed."""

from __future__ import annotations

from pathlib import Path

import pytest
from sqlalchemy import func, select
from test_store_replay import fill
from typer.testing import CliRunner

from cbfsac_cli.cli.main import app
from cbfsac_cli.errors import UsageError
from cbfsac_cli.store import list_policies, load_policy, open_store, save_policy
from cbfsac_cli.store.models import Transition
from cbfsac_cli.store.prune import prune

runner = CliRunner()
BLOB = bytes(range(256)) * 4096  # 1 MB of weights per version


def _store(tmp_path: Path, url: str | None = None):  # noqa: ANN202 - Engine
    engine = open_store(url or f"sqlite:///{tmp_path / 'prune.db'}", create=True)
    parent = None
    for controller in ("mpc", "mpc", "mpc", "pd", "pd"):
        parent = save_policy(engine, BLOB, parent, 0, controller, {})
    fill(engine, 4, 100)  # 400 transitions
    return engine


def test_dry_run_counts_and_changes_nothing(tmp_path: Path) -> None:
    engine = _store(tmp_path)
    result = prune(engine, keep_policies=1, keep_transitions=150, dry_run=True)
    assert (result.policies, result.policy_bytes, result.transitions) == (3, 3 * len(BLOB), 250)
    assert all(load_policy(engine, v)[1] == BLOB for v in (1, 2, 3, 4, 5))
    with engine.connect() as conn:
        assert conn.execute(select(func.count()).select_from(Transition)).scalar_one() == 400


def test_prune_keeps_the_newest_per_controller_and_all_metadata_and_frees_the_file(tmp_path: Path) -> None:
    engine = _store(tmp_path)
    result = prune(engine, keep_policies=1, keep_transitions=150)
    assert result.policies == 3 and result.transitions == 250
    assert result.file_bytes_after < 2.5e6 < result.file_bytes_before  # vacuumed: 2 of 5 MB of weights left
    assert [p.version for p in list_policies(engine)] == [1, 2, 3, 4, 5]  # lineage kept
    assert load_policy(engine, "latest", controller="mpc")[0] == 3
    assert load_policy(engine, "latest", controller="pd")[0] == 5
    with pytest.raises(UsageError, match="version 2 was pruned"):
        load_policy(engine, 2)
    with engine.connect() as conn:
        ids = [i for (i,) in conn.execute(select(Transition.id).order_by(Transition.id))]
    assert len(ids) == 150 and ids[-1] == 400  # the newest ones


def test_prune_command_says_what_it_would_free(tmp_path: Path) -> None:
    _store(tmp_path)
    url = f"sqlite:///{tmp_path / 'prune.db'}"
    out = runner.invoke(app, ["--db", url, "db", "prune", "--keep-policies", "2", "--dry-run"])
    assert out.exit_code == 0, out.output
    assert "would drop the weights of 1 policy versions (1.0 MB) and 0 transitions" in out.output
    empty = runner.invoke(app, ["--db", url, "db", "prune"])
    assert empty.exit_code == 2 and "--keep-policies" in empty.output


def test_prune_on_postgresql_vacuums_the_pruned_tables_and_says_their_bytes(pg_url: str) -> None:
    import os

    engine = open_store(pg_url, create=True)
    parent = None
    for controller in ("mpc", "mpc", "mpc", "pd"):  # weights PostgreSQL cannot compress away: 1 MB each on disk
        parent = save_policy(engine, os.urandom(len(BLOB)), parent, 0, controller, {})
    fill(engine, 4, 100)
    plain = prune(engine, keep_policies=2)  # VACUUM: the space is reused by later writes, the bytes are said
    assert plain.policies == 1 and plain.file_bytes_before > 3.5e6 and plain.file_bytes_after is not None
    full = runner.invoke(app, ["--db", pg_url, "db", "prune", "--keep-policies", "1", "--full"])
    assert full.exit_code == 0 and "pruned tables on disk" in full.output
    with engine.connect() as conn:  # VACUUM FULL rewrote them: the dropped weights are off the disk
        tables = ("policies", "transitions")
        size = sum(conn.execute(select(func.pg_total_relation_size(t))).scalar_one() for t in tables)
    assert size < 2.5e6 < plain.file_bytes_before
