"""Alembic migrations of the experience store: upgrade from empty, models == head, the schema check."""

from __future__ import annotations

from pathlib import Path

import pytest
from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from sqlalchemy import inspect

from cbfsac_cli.errors import SchemaError, UsageError
from cbfsac_cli.store import check_at_head, current_revision, head_revision, make_engine, open_store, upgrade
from cbfsac_cli.store.models import Base
from cbfsac_cli.store.schema import alembic_config, downgrade, is_empty, migrations_dir


@pytest.fixture
def url(tmp_path: Path) -> str:
    (tmp_path / "nested").mkdir()  # the store's folder must exist: cbfsac creates the file, never directories
    return f"sqlite:///{tmp_path / 'nested' / 'store.db'}"


@pytest.fixture(params=["sqlite", "postgresql"])
def any_url(request: pytest.FixtureRequest, url: str) -> str:
    """A new store on each backend: a SQLite file, a database of the session's throwaway PostgreSQL server."""
    return url if request.param == "sqlite" else request.getfixturevalue("pg_url")


def test_upgrade_from_empty_reaches_head_and_creates_every_table(any_url: str) -> None:
    engine = make_engine(any_url)
    assert current_revision(engine) is None
    before, after = upgrade(engine)
    assert (before, after) == (None, head_revision())
    tables = set(inspect(engine).get_table_names())
    assert set(Base.metadata.tables) <= tables
    check_at_head(engine)  # does not raise


def test_models_match_head_revision(any_url: str) -> None:
    engine = make_engine(any_url)
    upgrade(engine)
    with engine.connect() as conn:
        context = MigrationContext.configure(conn, opts={"compare_type": True})
        diffs = compare_metadata(context, Base.metadata)
    assert diffs == []


def test_check_at_head_on_empty_store_names_the_upgrade_command(any_url: str) -> None:
    engine = make_engine(any_url)
    with pytest.raises(SchemaError, match=r"is empty: run `cbfsac db upgrade`") as raised:
        check_at_head(engine)
    assert raised.value.exit_code == 3


def test_check_at_head_on_old_revision_names_both_revisions(any_url: str) -> None:
    engine = make_engine(any_url)
    upgrade(engine)
    downgrade(engine, "0001")  # a real older revision: `db upgrade` migrates it (an unknown one it cannot)
    message = rf"at revision 0001, the code needs {head_revision()}: run `cbfsac db upgrade`"
    with pytest.raises(SchemaError, match=message):
        check_at_head(engine)
    with pytest.raises(SchemaError, match="cbfsac db upgrade"):
        open_store(any_url, create=True)  # an old store is never migrated implicitly


def test_downgrade_to_base_then_upgrade_again(any_url: str) -> None:
    engine = make_engine(any_url)
    upgrade(engine)
    downgrade(engine, "base")
    assert current_revision(engine) is None
    assert set(inspect(engine).get_table_names()) == {"alembic_version"}
    assert is_empty(engine)
    assert upgrade(engine) == (None, head_revision())


def test_open_store_read_only_does_not_create_a_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "missing.db"
    with pytest.raises(SchemaError, match="does not exist: run `cbfsac db upgrade`"):
        open_store(f"sqlite:///{path}")
    assert not path.exists()


def test_open_store_create_builds_a_new_store_at_head(url: str) -> None:
    engine = open_store(url, create=True)
    assert current_revision(engine) == head_revision()
    assert Path(url.removeprefix("sqlite:///")).is_file()
    open_store(url)  # now opens read-only without complaint


def test_sqlite_connections_get_wal_normal_sync_busy_timeout_foreign_keys(url: str) -> None:
    engine = make_engine(url)
    with engine.connect() as conn:
        pragma = {name: conn.exec_driver_sql(f"PRAGMA {name}").scalar() for name in
                  ("journal_mode", "synchronous", "busy_timeout", "foreign_keys")}
    assert pragma == {"journal_mode": "wal", "synchronous": 1, "busy_timeout": 30000, "foreign_keys": 1}


def test_migrations_dir_holds_env_and_the_initial_revision() -> None:
    folder = migrations_dir()
    assert (folder / "env.py").is_file()
    assert (folder / "versions" / "0001_initial.py").is_file()


def test_engine_from_url_is_lazy_and_needs_no_file_at_import(tmp_path: Path) -> None:
    make_engine(f"sqlite:///{tmp_path / 'lazy.db'}")
    assert not (tmp_path / "lazy.db").exists()  # the file only on first connect


def test_engine_never_creates_the_directory_of_a_mistyped_path(tmp_path: Path) -> None:
    with pytest.raises(UsageError, match=rf"directory {tmp_path / 'a' / 'b'} does not exist") as raised:
        make_engine(f"sqlite:///{tmp_path / 'a' / 'b' / 'lazy.db'}")
    assert raised.value.exit_code == 2
    assert not (tmp_path / "a").exists()


def test_migrations_dir_prefers_the_wheel_package(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "env.py").write_text("")
    monkeypatch.setattr("importlib.resources.files", lambda name: tmp_path)
    assert migrations_dir() == tmp_path


def test_head_renders_for_postgresql_offline(capsys: pytest.CaptureFixture[str]) -> None:
    command.upgrade(alembic_config("postgresql://user@localhost/cbfsac"), "head", sql=True)
    sql = capsys.readouterr().out
    assert "CREATE TABLE transitions" in sql and "id BIGSERIAL NOT NULL" in sql
    assert "weights BYTEA NOT NULL" in sql and "config JSON NOT NULL" in sql
    assert "theta FLOAT NOT NULL" in sql and "done BOOLEAN NOT NULL" in sql


def test_0003_keeps_a_filled_store_and_trains_its_old_rows_with_the_rates_they_were_collected_with(
        any_url: str) -> None:
    """Revision 0003 adds transitions.action on a store full of rows stored without it: every row stays, their
    action reads NULL (NaN in the window), new rows store theirs (SQLite VALUES, PostgreSQL COPY), and the
    learner trains on the old ones by unscaling alpha_dot with the collecting run's rates, so a changed
    --set of the alpha_dot range afterwards trains identically."""
    import numpy as np
    import torch
    from sqlalchemy import func, select

    from cbfsac_cli.config import load_config
    from cbfsac_cli.rl.state import STATE_FIELDS
    from cbfsac_cli.runtime.learning import learner
    from cbfsac_cli.store import record_episode, start_run
    from cbfsac_cli.store.models import Transition
    from cbfsac_cli.store.replay import load_recent

    cfg = load_config(overrides=["sac.batch_size=16", "sac.hidden=[16, 16]"])
    engine = make_engine(any_url)
    upgrade(engine)
    run = start_run(engine, "collect", "test", cfg.to_json(), "test")
    rng = np.random.default_rng(0)

    def episode(world: int, with_action: bool) -> dict[str, np.ndarray]:
        n = 30
        unit = rng.uniform(-1, 1, n)
        parts = {"s": rng.normal(size=(n, len(STATE_FIELDS))), "a": unit * 3.0, "r": rng.normal(size=n),
                 "s_next": rng.normal(size=(n, len(STATE_FIELDS))), "done": np.eye(1, n, n - 1, dtype=bool)[0],
                 "truncated": np.zeros(n, bool)}  # PD's alpha_dot range is +-3.0 in the run's config
        if with_action:
            parts["action"] = unit
        meta = {"world_set": "own", "world_id": world, "controller": "pd", "cbf_mode": "sac", "outcome": "success"}
        record_episode(engine, run, meta, parts)
        return parts

    old = [episode(w, with_action=False) for w in (1, 2)]
    downgrade(engine, "0002")  # the store as the code before 0003 left it, its rows without the column
    assert "action" not in {c["name"] for c in inspect(engine).get_columns("transitions")}
    assert upgrade(engine) == ("0002", head_revision())
    new = episode(3, with_action=True)
    with engine.connect() as conn:
        assert conn.execute(select(func.count()).select_from(Transition)).scalar_one() == 90
    window = load_recent(engine, 1000, controller="pd")
    assert np.isnan(window.action[:60]).all()
    np.testing.assert_array_equal(window.action[60:], new["action"])
    np.testing.assert_array_equal(window.a[:60], np.concatenate([p["a"] for p in old]))

    trained = []
    for overrides in ([], ["zcbf.pd.alpha_dot_min=-1.0", "zcbf.pd.alpha_dot_max=1.0"]):
        now = load_config(overrides=["sac.batch_size=16", "sac.hidden=[16, 16]", *overrides])
        agent = learner.new_agent(cfg, "pd", seed=0)
        rates = learner.collection_rates(engine, window, now, "pd")
        np.testing.assert_allclose(learner.window_batch(window, now, "pd", rates).a.numpy()[:, 0],
                                   np.concatenate([*(p["a"] / 3.0 for p in old), new["action"]]), atol=1e-6)
        assert learner.train_round(engine, agent, now, "pd", 4, np.random.default_rng(1)).updates == 4
        trained.append(agent.actor.state_dict())
    for key, value in trained[0].items():
        assert torch.equal(value, trained[1][key]), key


def test_0004_fills_the_run_alpha_column_from_what_the_notes_held(url: str) -> None:
    import json

    from sqlalchemy import text

    from cbfsac_cli.config import load_config

    engine = make_engine(url)
    upgrade(engine)
    downgrade(engine, "0003")  # the store as the code before 0004 left it: the alpha lived in the notes
    config = json.loads(load_config().to_json())

    def run(notes: dict | None, kind: str = "eval") -> int:
        with engine.begin() as conn:
            conn.execute(text("INSERT INTO runs (kind, command, config, version, started_at, status, notes) "
                              "VALUES (:k, 'c', :cfg, 'v', CURRENT_TIMESTAMP, 'done', :n)"),
                         {"k": kind, "cfg": json.dumps(config), "n": None if notes is None else json.dumps(notes)})
            return int(conn.execute(text("SELECT MAX(id) FROM runs")).scalar_one())

    def row(cbf: str, alpha: float | None = None, version: int | None = None) -> dict:
        return {"controller": "mpc", "cbf": cbf, "robot": "jackal", "alpha": alpha, "policy_version": version}

    ids = {
        "sweep": run({"signature": {"rows": [row("const", 0.3)]}, "sweep": {"alphas": [0.3], "alpha": 0.3}}),
        "const default": run({"signature": {"rows": [row("const")]}}),
        "schedule": run({"signature": {"rows": [row("schedule")]}}),
        "sac": run({"signature": {"rows": [row("sac", version=7)]}}),
        "matrix": run({"signature": {"rows": [row("none"), row("const")]}}),
        "no notes": run(None),
        "collect": run({"signature": {"rows": [row("const", 2.0)]}}, kind="collect"),
    }
    upgrade(engine)
    with engine.connect() as conn:
        alpha = dict(conn.execute(text("SELECT id, alpha FROM runs")).all())
    assert {name: alpha[i] for name, i in ids.items()} == {
        "sweep": "0.3", "const default": repr(float(config["zcbf"]["mpc"]["alpha_const"])), "schedule": "schedule",
        "sac": "sac v7", "matrix": None, "no notes": None, "collect": None}
