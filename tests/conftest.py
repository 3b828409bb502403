"""Test-suite settings: hypothesis is derandomised under CI (CI=true) so a green run stays green; the throwaway
PostgreSQL server the store tests share."""

from __future__ import annotations

import itertools
import os

import pytest
from hypothesis import settings

settings.register_profile("ci", derandomize=True, deadline=None, print_blob=True)
settings.register_profile("dev", deadline=None)
settings.load_profile("ci" if os.environ.get("CI") else "dev")


# ------------------------------------------------------------------ a throwaway PostgreSQL server, started here
@pytest.fixture(scope="session")
def postgres_cluster():  # noqa: ANN201 - a devtools.local_services.PostgresCluster
    """One PostgreSQL cluster on 127.0.0.1 (a free port) for the whole session, stopped and removed at its end;
    the tests skip, saying why, where the server binaries (pg_config --bindir) or the driver are missing."""
    from devtools.local_services import postgres_unavailable, start_postgres

    reason = postgres_unavailable()
    if reason is not None:
        pytest.skip(f"no throwaway PostgreSQL here: {reason}")
    # fsync off: a test server loses nothing it needs on a crash, and the shared 2-core machines write less.
    cluster = start_postgres({"fsync": "off", "synchronous_commit": "off", "full_page_writes": "off",
                              "max_connections": "200"})
    yield cluster
    cluster.stop()


@pytest.fixture
def pg_url(postgres_cluster, request: pytest.FixtureRequest) -> str:  # noqa: ANN001
    """The URL of a new, empty database of the session's cluster, one per test."""
    name = "t_" + "".join(c if c.isalnum() else "_" for c in request.node.name.lower())[:40]
    return postgres_cluster.create_database(f"{name}_{next(_DATABASES)}")


_DATABASES = itertools.count()


# --------------------------------------------------------- a local Ray cluster: a head and one worker node
@pytest.fixture(scope="session")
def ray_cluster():  # noqa: ANN201 - a devtools.local_services.RayCluster
    """A Ray head and one worker node on this machine (1 CPU each, their own auth token and temp dir) for the
    session; every process they started is ended by pid at its end."""
    pytest.importorskip("ray", reason="ray is not installed (pip install 'cbfsac[ray]')")
    from devtools.local_services import start_ray

    cluster = start_ray(worker_nodes=1, cpus_per_node=1)
    yield cluster
    cluster.stop()
