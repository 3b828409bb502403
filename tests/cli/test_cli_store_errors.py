"""A store a newcomer gets wrong, through Typer's CliRunner: one line on stderr naming the thing, exit 2 or 3, and
hints that are commands which work as printed (carrying the --db the user gave)."""

from __future__ import annotations

import importlib.util
import json
import re
import shlex
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
from sqlalchemy import Engine, text
from sqlalchemy.exc import OperationalError
from typer.testing import CliRunner, Result

from cbfsac_cli.cli.main import app
from cbfsac_cli.cli.state import carry_db
from cbfsac_cli.errors import PolicyBlobError, StoreError
from cbfsac_cli.geometry.world import World
from cbfsac_cli.store import (
    head_revision,
    list_runs,
    make_engine,
    open_store,
    record_episode,
    save_policy,
    save_world_set,
    start_run,
)
from cbfsac_cli.store.engine import POSTGRES_EXTRA, store_error
from cbfsac_cli.store.policies import load_readable_policy
from cbfsac_cli.store.replay import count_transitions
from cbfsac_cli.store.schema import downgrade

runner = CliRunner()
ROOT = Path(__file__).resolve().parents[2]
HAS_PSYCOPG = importlib.util.find_spec("psycopg") is not None


def _url(tmp_path: Path, name: str = "store.db") -> str:
    return f"sqlite:///{tmp_path / name}"


def _run(url: str | None, *args: str, env: dict[str, str] | None = None) -> Result:
    return runner.invoke(app, [*(["--db", url] if url else []), *args], env=env)


def _one_line_error(result: Result, code: int) -> str:
    """The stderr of a failed command, checked to be exactly one `error: ...` line, no traceback."""
    assert result.exit_code == code, (result.exit_code, result.output, result.exception)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr
    assert "Traceback" not in result.output
    return lines[0]


def _hint(line: str, command: str) -> list[str]:
    """The backticked `cbfsac ... <command> ...` suggested in an error line, as argv after `cbfsac`."""
    found = [c for c in re.findall(r"`(cbfsac [^`]*)`", line) if f" {command}" in c]
    assert found, line
    return shlex.split(found[0])[1:]


def _world(set_name: str = "barn", world_id: int = 0) -> World:
    grid = np.zeros((30, 30), np.uint8)
    return World(set_name, world_id, grid, grid, np.array([[15, 0], [15, 1]]))


def _episode(engine: Engine, run: int, controller: str, world_id: int, steps: int) -> None:
    meta = {"world_set": "own", "world_id": world_id, "controller": controller, "cbf_mode": "sac",
            "outcome": "success"}
    parts = [np.zeros((steps, 9)), np.zeros(steps), np.zeros(steps), np.zeros((steps, 9)), np.zeros(steps, bool),
             np.zeros(steps, bool)]
    record_episode(engine, run, meta, parts)


# ------------------------------------------------------------------------------------------ 1. the store URL
@pytest.mark.parametrize("how", ["option", "env"])
def test_a_string_that_is_no_url_is_named_in_one_line(how: str) -> None:
    result = _run("notaurl", "db", "stats") if how == "option" else _run(None, "db", "stats",
                                                                         env={"CBFSAC_DB": "garbage"})
    line = _one_line_error(result, 2)
    assert ("'notaurl'" if how == "option" else "'garbage'") in line and "sqlite:///" in line


def test_postgresql_without_its_driver_names_the_extra_to_install(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "psycopg", None)  # as on a machine without the driver
    line = _one_line_error(_run("postgresql://cbfsac:secret@127.0.0.1:1/store", "db", "stats"), 3)
    assert POSTGRES_EXTRA in line and "'psycopg'" in line
    assert "secret" not in line and "postgresql://cbfsac:***@127.0.0.1:1/store" in line


def test_the_postgres_and_ray_extras_are_declared_and_in_dev() -> None:
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    assert extras["postgres"] == ["psycopg[binary]>=3.1"]
    assert extras["ray"][0].startswith("ray>=")
    assert set(extras["postgres"]) | set(extras["ray"]) <= set(extras["dev"])  # `make test` runs their tests
    assert POSTGRES_EXTRA == "pip install 'cbfsac[postgres]'"


@pytest.mark.skipif(not HAS_PSYCOPG, reason="psycopg is not installed (pip install 'cbfsac[postgres]')")
def test_an_unreachable_postgresql_store_is_one_line_with_the_password_masked() -> None:
    line = _one_line_error(_run("postgresql://cbfsac:secret@127.0.0.1:1/nope", "db", "stats"), 3)
    assert "cannot use store postgresql://cbfsac:***@127.0.0.1:1/nope" in line and "secret" not in line


def test_a_database_failure_is_one_line_with_the_password_masked() -> None:
    driver = Exception('connection to server at "db.lab", port 5432 failed: FATAL:  database "nope" does not '
                       'exist (user cbfsac, password secret)\nHINT: a second line')
    error = store_error(OperationalError("SELECT 1", {}, driver), "postgresql://cbfsac:secret@db.lab/nope")
    assert isinstance(error, StoreError) and error.exit_code == 3
    message = str(error)
    assert "\n" not in message and "secret" not in message and 'database "nope" does not exist' in message
    assert message.startswith("cannot use store postgresql://cbfsac:***@db.lab/nope: ")


@pytest.mark.parametrize(
    "args",
    [["db", "stats"], ["db", "upgrade"], ["db", "prune", "--keep-policies", "1"], ["policy", "list"],
     ["report", "--out", "rep"], ["worlds", "list", "barn:all"], ["train"], ["eval", "--worlds", "own:0"]],
)
def test_a_store_file_that_is_not_sqlite_is_named_by_every_command(tmp_path: Path, args: list[str]) -> None:
    (tmp_path / "store.db").write_text("these are my notes, not a database\n" * 200)
    line = _one_line_error(_run(_url(tmp_path), *args), 3)
    assert f"{tmp_path / 'store.db'} is not a SQLite database" in line


def test_a_store_failing_mid_command_is_one_line(tmp_path: Path) -> None:
    url = _url(tmp_path)
    open_store(url, create=True)
    with make_engine(url).begin() as conn:
        conn.execute(text("DROP TABLE policies"))  # at head by its version row, yet damaged
    line = _one_line_error(_run(url, "policy", "list"), 3)
    assert line == f"error: cannot use store {url}: no such table: policies"


def test_a_store_path_that_is_a_directory_is_named(tmp_path: Path) -> None:
    line = _one_line_error(_run(f"sqlite:///{tmp_path}", "db", "upgrade"), 2)
    assert f"{tmp_path} is a directory" in line


# -------------------------------------------------------------------------------- 2. an unreadable policy blob
def _corrupt_store(tmp_path: Path) -> str:
    url = _url(tmp_path)
    save_policy(open_store(url, create=True), b"\x80\x02garbage" * 64, None, 0, "mpc", None)
    return url


def test_a_corrupt_policy_blob_is_one_line_without_torch_advice(tmp_path: Path) -> None:
    result = _run(_corrupt_store(tmp_path), "policy", "export", "1", "--out", str(tmp_path / "a.pt"))
    line = _one_line_error(result, 3)
    assert "corrupt" in line and "weights_only" not in line and "torch.load" not in line
    assert not (tmp_path / "a.pt").exists()


@pytest.mark.parametrize("args", [["train", "--updates", "1"],
                                  ["collect", "--worlds", "own:0", "--episodes-per-world", "1"]])
def test_a_corrupt_policy_fails_the_run_with_its_reason(tmp_path: Path, args: list[str]) -> None:
    url = _corrupt_store(tmp_path)
    line = _one_line_error(_run(url, *args), 3)
    assert "corrupt" in line and "weights_only" not in line
    (run,) = list_runs(make_engine(url))
    reason = json.loads(run.notes)["error"]
    assert run.status == "failed" and "corrupt" in reason and "weights_only" not in reason


def test_load_readable_policy_names_the_version_of_unreadable_weights(tmp_path: Path) -> None:
    engine = open_store(_url(tmp_path), create=True)
    save_policy(engine, b"not a checkpoint", None, 0, "mpc", None)
    with pytest.raises(PolicyBlobError, match=r"policy version 1: its stored weights are unreadable") as raised:
        load_readable_policy(engine, "latest", controller="mpc")
    assert raised.value.exit_code == 3 and "weights_only" not in str(raised.value)


# ------------------------------------------------------------------ 3. stores `db upgrade` cannot migrate
def test_a_store_of_a_newer_cbfsac_says_so_and_upgrade_does_not_crash(tmp_path: Path) -> None:
    url = _url(tmp_path)
    assert _run(url, "db", "upgrade").exit_code == 0
    with make_engine(url).begin() as conn:
        conn.execute(text("UPDATE alembic_version SET version_num = '0099'"))
    for args in (["db", "stats"], ["db", "upgrade"], ["policy", "list"]):
        line = _one_line_error(_run(url, *args), 3)
        assert "at revision 0099" in line and "newer cbfsac" in line and "db upgrade" not in line


@pytest.mark.parametrize("lost", ["row", "table"])
def test_a_store_without_its_version_row_is_stamped_as_the_hint_says(tmp_path: Path, lost: str) -> None:
    url = _url(tmp_path)
    assert _run(url, "db", "upgrade").exit_code == 0
    with make_engine(url).begin() as conn:
        conn.execute(text("DELETE FROM alembic_version" if lost == "row" else "DROP TABLE alembic_version"))
    stats = _one_line_error(_run(url, "db", "stats"), 3)
    upgrade = _one_line_error(_run(url, "db", "upgrade"), 3)  # was: CommandError "table runs already exists"
    assert "no schema version" in upgrade and "already exists" not in upgrade
    fix = _hint(stats, "stamp")
    assert fix == ["--db", url, "db", "stamp", head_revision()]
    assert runner.invoke(app, fix).exit_code == 0
    assert _run(url, "db", "stats").exit_code == 0


def test_an_older_store_without_its_version_row_is_stamped_then_upgraded(tmp_path: Path) -> None:
    url = _url(tmp_path)
    engine = open_store(url, create=True)
    downgrade(engine, "0001")
    with engine.begin() as conn:
        conn.execute(text("DELETE FROM alembic_version"))
    line = _one_line_error(_run(url, "db", "stats"), 3)
    stamped = runner.invoke(app, _hint(line, "stamp"))  # `db stamp 0001`
    assert stamped.exit_code == 0 and f"run `cbfsac --db {url} db upgrade`" in stamped.output
    assert runner.invoke(app, _hint(line, "upgrade")).exit_code == 0
    assert _run(url, "db", "stats").exit_code == 0


def test_stamp_refuses_a_revision_the_tables_do_not_match(tmp_path: Path) -> None:
    url = _url(tmp_path)
    assert _run(url, "db", "upgrade").exit_code == 0
    assert "already" in _one_line_error(_run(url, "db", "stamp", "0001"), 2)
    with make_engine(url).begin() as conn:
        conn.execute(text("DELETE FROM alembic_version"))
    assert f"they match {head_revision()}" in _one_line_error(_run(url, "db", "stamp", "0001"), 2)
    assert "unknown revision" in _one_line_error(_run(url, "db", "stamp", "abc"), 2)


# --------------------------------------------------------------------------- 4. a mistyped SQLite path
@pytest.mark.parametrize("args", [["db", "upgrade"], ["db", "stats"], ["eval", "--worlds", "own:0"],
                                  ["worlds", "list", "barn"]])
def test_a_missing_directory_is_named_and_never_created(tmp_path: Path, args: list[str]) -> None:
    line = _one_line_error(_run(f"sqlite:///{tmp_path / 'no' / 'dir' / 'x.db'}", *args), 2)
    assert f"directory {tmp_path / 'no' / 'dir'} does not exist" in line
    assert not (tmp_path / "no").exists()


def test_db_upgrade_creates_the_file_in_an_existing_directory(tmp_path: Path) -> None:
    assert _run(_url(tmp_path, "new.db"), "db", "upgrade").exit_code == 0
    assert (tmp_path / "new.db").is_file()


# ------------------------------------------------------------------------- 5. hints that work as printed
def test_hints_carry_the_db_option_and_work_as_printed(tmp_path: Path) -> None:
    url = _url(tmp_path)
    line = _one_line_error(_run(url, "db", "stats"), 3)
    assert runner.invoke(app, _hint(line, "upgrade")).exit_code == 0  # `cbfsac --db URL db upgrade`
    assert _run(url, "db", "stats").exit_code == 0


def test_a_store_named_by_env_needs_no_db_in_its_hints(tmp_path: Path) -> None:
    line = _one_line_error(_run(None, "db", "stats", env={"CBFSAC_DB": _url(tmp_path)}), 3)
    assert "`cbfsac db upgrade`" in line


def test_carried_urls_are_quoted_and_keep_passwords_masked() -> None:
    text_ = "run `cbfsac db upgrade`; the default is sqlite:///cbfsac.db (see cbfsac_cli)"
    carried = carry_db(text_, "postgresql://me:secret@db.lab/cbfsac")
    assert carried == ("run `cbfsac --db 'postgresql://me:***@db.lab/cbfsac' db upgrade`; the default is "
                       "sqlite:///cbfsac.db (see cbfsac_cli)")
    assert carry_db(text_, None) == text_


def test_a_missing_policy_on_an_empty_store_suggests_collect_first(tmp_path: Path) -> None:
    url = _url(tmp_path)
    open_store(url, create=True)
    line = _one_line_error(_run(url, "policy", "export", "999", "--out", str(tmp_path / "a.pt")), 2)
    assert _hint(line, "collect") == ["--db", url, "collect", "--controller", "mpc"]
    assert line.index("collect") < line.index("train")  # `train` alone fails here: replay buffer empty


def test_a_missing_policy_beside_experience_suggests_train(tmp_path: Path) -> None:
    url = _url(tmp_path)
    engine = open_store(url, create=True)
    _episode(engine, start_run(engine, "collect", "c", {}, "v"), "pd", 0, 5)
    line = _one_line_error(_run(url, "policy", "export", "latest", "--out", str(tmp_path / "a.pt")), 2)
    assert "for controller" not in line
    assert _hint(line, "collect") == ["--db", url, "collect", "--controller", "mpc"]  # no mpc experience
    save_policy(engine, b"w", None, 0, "pd", None)
    line = _one_line_error(_run(url, "policy", "export", "7", "--out", str(tmp_path / "a.pt")), 2)
    assert "no policy 7 in the store (it holds version 1)" in line and _hint(line, "policy list")


def test_an_unknown_world_set_names_the_import_command(tmp_path: Path) -> None:
    url = _url(tmp_path)
    missing = _one_line_error(_run(url, "worlds", "list", "barn:all"), 2)  # the store does not exist yet
    assert not (tmp_path / "store.db").exists()
    open_store(url, create=True)
    stored = _one_line_error(_run(url, "worlds", "list", "barn:all"), 2)
    for line in (missing, stored):
        assert "world set 'barn' is not in" in line
        assert _hint(line, "import-barn") == ["--db", url, "worlds", "import-barn", "DIR", "--name", "barn"]


# ---------------------------------------------------------------------------- 6. a bare world-set name
def test_a_bare_set_name_means_the_whole_set(tmp_path: Path) -> None:
    url = _url(tmp_path)
    save_world_set(open_store(url, create=True), "barn", [_world("barn", 3), _world("barn", 5)])
    result = _run(url, "worlds", "list", "barn", "--json")
    assert result.exit_code == 0, result.output
    assert [(w["set"], w["id"]) for w in json.loads(result.output)] == [("barn", 3), ("barn", 5)]


def test_a_typo_of_a_split_is_still_refused() -> None:
    assert "did you mean 'test'" in _one_line_error(_run(None, "worlds", "list", "tset"), 2)


# ----------------------------------------------------------------------- 7. what `policy list` / `db stats` count
def test_transitions_are_counted_per_controller(tmp_path: Path) -> None:
    engine = open_store(_url(tmp_path), create=True)
    run = start_run(engine, "collect", "c", {}, "v")
    _episode(engine, run, "mpc", 0, 4)
    _episode(engine, run, "pd", 1, 7)
    assert (count_transitions(engine), count_transitions(engine, "mpc"), count_transitions(engine, "pd")) == (11, 4, 7)


def test_db_stats_counts_the_built_in_worlds_as_usable(tmp_path: Path) -> None:
    url = _url(tmp_path)
    save_world_set(open_store(url, create=True), "barn", [_world()])
    result = _run(url, "db", "stats")
    assert result.exit_code == 0, result.output
    out = " ".join(result.output.split())
    assert "usable worlds │ 301 (300 built in + 1 imported)" in out
    assert "own │ 300 │ built in" in out and "barn │ 1 │ imported" in out


def test_a_password_with_a_bare_at_sign_is_masked_whole_and_parsed_whole() -> None:
    from cbfsac_cli.store.engine import display_url, parse_url

    url = "postgresql://cbf:s3cr@ret@db.lab:5432/store"  # the user did not write %40
    assert display_url(url) == "postgresql://cbf:***@db.lab:5432/store"
    parsed = parse_url(url)
    assert (parsed.password, parsed.host, parsed.database) == ("s3cr@ret", "db.lab", "store")
    assert display_url("postgresql://cbf:s3cr%40ret@db.lab/store") == "postgresql://cbf:***@db.lab/store"
    assert parse_url("sqlite:////tmp/a@b/store.db").database == "/tmp/a@b/store.db"  # no netloc: untouched


def test_a_sqlite_file_that_cannot_be_opened_or_written_says_what_to_check() -> None:
    url = "sqlite:////srv/locked/store.db"
    unopenable = store_error(OperationalError("SELECT 1", {}, Exception("unable to open database file")), url)
    assert isinstance(unopenable, StoreError)
    assert "write the folder /srv/locked" in str(unopenable) and "-wal" in str(unopenable)
    readonly = store_error(OperationalError("UPDATE", {}, Exception("attempt to write a readonly database")), url)
    assert "may only read the store" in str(readonly) and "runs and report still work" in str(readonly)
