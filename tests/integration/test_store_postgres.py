"""The store on a real PostgreSQL server (a throwaway cluster the session starts, see tests/conftest.py): writers
take one at a time and ids follow commit order, and every way a newcomer gets the server wrong is one line
naming the URL (password masked) and the fix, exit 2 or 3, no traceback. The migrations and the replay buffer
run on it in test_migrations.py and test_store_replay.py (their backend-parametrised fixtures)."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from sqlalchemy import select, text
from typer.testing import CliRunner, Result

from cbfsac_cli.cli.main import app
from cbfsac_cli.store import open_store, record_episode, start_run, write_scope
from cbfsac_cli.store.models import Transition
from cbfsac_cli.store.replay import load_recent, max_transition_id, transitions_since
from cbfsac_cli.store.schema import downgrade
from devtools.local_services import free_port

runner = CliRunner()
META = {"world_set": "own", "world_id": 1, "controller": "pd", "cbf_mode": "sac", "outcome": "success"}


def _tuples(n: int, first: float) -> dict[str, np.ndarray]:
    s = np.zeros((n, 9))
    s[:, 0] = first + np.arange(n)
    return {"s": s, "a": np.zeros(n), "r": np.zeros(n), "s_next": s, "done": np.zeros(n, bool),
            "truncated": np.zeros(n, bool)}


def _one_line_error(result: Result, code: int) -> str:
    assert result.exit_code == code, (result.exit_code, result.output, result.exception)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr
    assert "Traceback" not in result.output
    return lines[0]


def test_a_writer_waits_for_the_one_before_it_and_ids_follow_commit_order(pg_url: str) -> None:
    """A collector whose transaction is open holds the write lock: a second writer waits and draws its ids
    after it, so a watcher's bookmark (max id) taken meanwhile skips nothing that commits later."""
    engine = open_store(pg_url, create=True)
    run = start_run(engine, "collect", "t", {}, "t")
    first_open, release, order = threading.Event(), threading.Event(), []

    def slow_writer() -> None:
        with write_scope(engine) as conn:
            conn.execute(text("SELECT 1"))  # the lock is taken as the transaction begins
            first_open.set()
            release.wait(10)
            order.append("first")
        record_episode(engine, run, META | {"trial": 0}, _tuples(30, 0))

    def second_writer() -> None:
        first_open.wait(10)
        record_episode(engine, run, META | {"trial": 1}, _tuples(20, 1000))
        order.append("second")

    threads = [threading.Thread(target=slow_writer), threading.Thread(target=second_writer)]
    for thread in threads:
        thread.start()
    first_open.wait(10)
    time.sleep(0.5)  # the second writer is now blocked on the lock, not finished
    bookmark = max_transition_id(engine)
    assert order == [] and bookmark == 0
    release.set()
    for thread in threads:
        thread.join(20)
    assert order[0] == "first"
    assert transitions_since(engine, bookmark) == 50  # every tuple counted past the bookmark
    window = load_recent(engine, 20, controller="pd")
    with engine.connect() as conn:
        ids = [i for (i,) in conn.execute(select(Transition.id).order_by(Transition.id))]
    assert ids == sorted(ids) and len(set(ids)) == 50
    assert window.ids.size == 20


def test_batched_inserts_round_trip_every_value_exactly(pg_url: str) -> None:
    """COPY in binary: 1,003 rows (not a multiple of anything), extreme floats, flags, step numbering."""
    engine = open_store(pg_url, create=True)
    rng = np.random.default_rng(3)
    n = 1003
    data = {"s": rng.normal(size=(n, 9)) * 1e300, "a": rng.normal(size=n) * 1e-300, "r": -rng.random(n),
            "s_next": rng.normal(size=(n, 9)), "done": rng.random(n) < 0.5, "truncated": rng.random(n) < 0.5}
    episode = record_episode(engine, start_run(engine, "collect", "t", {}, "t"), META, data)
    from cbfsac_cli.store import episode_transitions

    back = episode_transitions(engine, episode)
    np.testing.assert_array_equal(back.step, np.arange(n))
    for key in ("s", "a", "r", "s_next", "done", "truncated"):
        np.testing.assert_array_equal(getattr(back, key), data[key])


# ------------------------------------------------------------------------------------ one-line errors, exit 2/3
def test_a_wrong_password_names_the_url_masked_and_the_fix(postgres_cluster) -> None:  # noqa: ANN001
    url = postgres_cluster.url(password="not-the-password")
    line = _one_line_error(runner.invoke(app, ["--db", url, "db", "stats"]), 3)
    assert "password authentication failed" in line and "not-the-password" not in line
    assert f"postgresql+psycopg://cbfsac:***@127.0.0.1:{postgres_cluster.port}/cbfsac" in line
    assert "check the user and password" in line


def test_a_missing_database_says_how_to_create_it(postgres_cluster) -> None:  # noqa: ANN001
    line = _one_line_error(runner.invoke(app, ["--db", postgres_cluster.url("nope"), "db", "upgrade"]), 3)
    assert 'database "nope" does not exist' in line
    assert f"createdb -h 127.0.0.1 -p {postgres_cluster.port} -U cbfsac nope" in line


def test_a_server_that_refuses_the_connection_is_named_with_its_port() -> None:
    port = free_port()  # nothing listens there
    line = _one_line_error(runner.invoke(app, ["--db", f"postgresql://me:pw@127.0.0.1:{port}/x", "db", "stats"]), 3)
    assert f"postgresql://me:***@127.0.0.1:{port}/x" in line and "Connection refused" in line
    assert f"listening on 127.0.0.1:{port}" in line


@pytest.mark.parametrize("url", ["postgresql://me:pw@127.0.0.1:abc/x", "postgresql://me:pw@127.0.0.1:99999/x"])
def test_a_bad_port_in_the_url_is_a_usage_error(url: str) -> None:
    line = _one_line_error(runner.invoke(app, ["--db", url, "db", "stats"]), 2)
    assert "me:***@" in line and ":pw@" not in line


def test_a_store_at_an_old_schema_names_db_upgrade_and_upgrade_works(pg_url: str) -> None:
    downgrade(open_store(pg_url, create=True), "0001")
    line = _one_line_error(runner.invoke(app, ["--db", pg_url, "policy", "list"]), 3)
    masked = pg_url.split(":", 2)
    assert "at revision 0001" in line and "db upgrade" in line and masked[2].split("@")[0] not in line
    assert runner.invoke(app, ["--db", pg_url, "db", "upgrade"]).exit_code == 0
    assert runner.invoke(app, ["--db", pg_url, "policy", "list"]).exit_code == 0



def test_a_password_with_a_bare_at_sign_connects_and_is_never_printed(postgres_cluster) -> None:  # noqa: ANN001
    import psycopg

    with psycopg.connect(host="127.0.0.1", port=postgres_cluster.port, user=postgres_cluster.user,
                         password=postgres_cluster.password, dbname="postgres", autocommit=True) as conn:
        conn.execute("CREATE ROLE at_user LOGIN SUPERUSER PASSWORD 'pa@ss@word'")
    postgres_cluster.create_database("at_sign")
    url = f"postgresql+psycopg://at_user:pa@ss@word@127.0.0.1:{postgres_cluster.port}/at_sign"
    result = runner.invoke(app, ["--db", url, "db", "upgrade"])
    assert result.exit_code == 0, result.stderr
    assert "pa@ss" not in result.output and "ss@word" not in result.output
    wrong = f"postgresql+psycopg://at_user:pa@ss@wrong@127.0.0.1:{postgres_cluster.port}/at_sign"
    line = _one_line_error(runner.invoke(app, ["--db", wrong, "db", "stats"]), 3)
    assert f"at_user:***@127.0.0.1:{postgres_cluster.port}" in line and "wrong" not in line and "pa@" not in line
