"""Throwaway services on 127.0.0.1 for the test suite and the bench scripts: a PostgreSQL cluster and Ray nodes.

Each is bounded (a free port, fixed CPUs, a start-up deadline), owned by its own process group or data
directory, and torn down by its own id: nothing here stops a server or node it did not start. Light to import
(no psycopg, no ray until a service starts).

PostgreSQL: the server binaries that `pg_config --bindir` names (initdb, pg_ctl). initdb refuses to run as
root, so as root the cluster is made and run by the `postgres` OS user (through runuser, or su), in a data
directory that user owns.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

#: The OS user that runs a throwaway cluster when this process is root.
PG_OS_USER = "postgres"
#: [s] Start-up deadlines.
PG_START_S = 60.0
RAY_START_S = 90.0


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


# ------------------------------------------------------------------------------------------------ PostgreSQL
def _pg_bindir() -> Path | None:
    """The PostgreSQL server binaries' directory, None when pg_config is missing."""
    pg_config = shutil.which("pg_config")
    if pg_config is None:
        return None
    try:
        out = subprocess.run([pg_config, "--bindir"], capture_output=True, text=True, timeout=10, check=True)
    except (OSError, subprocess.SubprocessError):
        return None
    return Path(out.stdout.strip())


def _as_user_prefix() -> list[str] | None:
    """The argv prefix that runs a server binary as a user initdb accepts; None when there is none."""
    if os.geteuid() != 0:
        return []
    try:
        import pwd

        pwd.getpwnam(PG_OS_USER)
    except KeyError:
        return None
    runuser = shutil.which("runuser")
    return [runuser, "-u", PG_OS_USER, "--"] if runuser else None


def postgres_unavailable() -> str | None:
    """Why a throwaway PostgreSQL cluster cannot start here (a skip reason), None when it can."""
    bindir = _pg_bindir()
    if bindir is None:
        return "PostgreSQL's pg_config is not on PATH (install the server, e.g. postgresql-15)"
    missing = [name for name in ("initdb", "pg_ctl", "postgres") if not (bindir / name).is_file()]
    if missing:
        return f"PostgreSQL's server binaries {missing} are not in {bindir} (install the server package)"
    if _as_user_prefix() is None:
        return f"running as root without a '{PG_OS_USER}' OS user (or runuser) for initdb"
    try:
        import psycopg  # noqa: F401
    except ImportError:
        return "psycopg is not installed (pip install 'cbfsac[postgres]')"
    return None


@dataclass
class PostgresCluster:
    """A running throwaway cluster: its superuser `user` with `password`, one database `database`."""

    root: Path
    port: int
    user: str
    password: str
    database: str
    _prefix: list[str]
    _bindir: Path
    _options: str = ""  # its postgres -c options, to start it again after a stop

    def url(self, database: str | None = None, password: str | None = None) -> str:
        """A SQLAlchemy URL of one database (this cluster's by default), psycopg 3 as the driver."""
        secret = self.password if password is None else password
        return f"postgresql+psycopg://{self.user}:{secret}@127.0.0.1:{self.port}/{database or self.database}"

    def create_database(self, name: str) -> str:
        """A new empty database on this cluster; its URL."""
        import psycopg

        with psycopg.connect(host="127.0.0.1", port=self.port, user=self.user, password=self.password,
                             dbname="postgres", autocommit=True) as conn:
            conn.execute(f'CREATE DATABASE "{name}"')
        return self.url(name)

    def restart(self, down_s: float = 0.0) -> float:
        """Restart the server: a fast stop (open sessions ended), `down_s` seconds with no server (connections
        refused), then a start with the same options; the seconds it took."""
        start = time.monotonic()
        ctl = [*self._prefix, str(self._bindir / "pg_ctl"), "-D", str(self.root / "data"), "-w", "-t",
               str(int(PG_START_S))]
        _run_logged([*ctl, "-m", "fast", "stop"], "pg_ctl stop", self.root / "server.log")
        time.sleep(down_s)
        _run_logged([*ctl, "-l", str(self.root / "server.log"), "-o", self._options, "start"], "pg_ctl start",
                    self.root / "server.log")
        return time.monotonic() - start

    def stop(self) -> None:
        """Stop the server (fast shutdown: open sessions are ended) and remove its data directory."""
        data = self.root / "data"
        if (data / "postmaster.pid").exists():
            subprocess.run([*self._prefix, str(self._bindir / "pg_ctl"), "-D", str(data), "-m", "fast", "-w",
                            "-t", "30", "stop"], capture_output=True, timeout=60)
        shutil.rmtree(self.root, ignore_errors=True)


def start_postgres(settings: dict[str, str] | None = None) -> PostgresCluster:
    """initdb a cluster in a new directory under the system temp dir, start it on a free port of 127.0.0.1 with
    password (scram) authentication over TCP only, and create its database. settings: postgres -c options
    (e.g. {"fsync": "off"} for tests). Raises RuntimeError with the server's log when it does not start."""
    reason = postgres_unavailable()
    if reason is not None:
        raise RuntimeError(reason)
    bindir, prefix = _pg_bindir(), _as_user_prefix()
    assert bindir is not None and prefix is not None
    # Not under pytest's tmp_path: its parents are private to root, and the server runs as another user.
    root = Path(tempfile.mkdtemp(prefix="cbfsac-pg-"))
    password = secrets.token_hex(12)
    (root / "pw").write_text(password + "\n")
    if prefix:
        shutil.chown(root, PG_OS_USER)
        shutil.chown(root / "pw", PG_OS_USER)
    cluster = PostgresCluster(root, free_port(), "cbfsac", password, "cbfsac", prefix, bindir)
    try:
        _run_logged([*prefix, str(bindir / "initdb"), "-D", str(root / "data"), "-U", cluster.user,
                     f"--pwfile={root / 'pw'}", "--auth=scram-sha-256", "-E", "UTF8", "--no-instructions"],
                    "initdb")
        options = {"listen_addresses": "127.0.0.1", "port": str(cluster.port), "unix_socket_directories": "",
                   "max_connections": "60", **(settings or {})}
        flags = " ".join(f"-c {key}={value}" for key, value in options.items())
        cluster._options = flags
        _run_logged([*prefix, str(bindir / "pg_ctl"), "-D", str(root / "data"), "-l", str(root / "server.log"),
                     "-o", flags, "-w", "-t", str(int(PG_START_S)), "start"], "pg_ctl start", root / "server.log")
        cluster.create_database(cluster.database)
    except BaseException:
        cluster.stop()
        raise
    return cluster


def _run_logged(argv: list[str], what: str, log: Path | None = None) -> None:
    done = subprocess.run(argv, capture_output=True, text=True, timeout=PG_START_S + 30)
    if done.returncode != 0:
        tail = log.read_text()[-2000:] if log is not None and log.exists() else ""
        raise RuntimeError(f"{what} failed ({done.returncode}): {done.stderr[-2000:]}{tail}")


@contextlib.contextmanager
def postgres(settings: dict[str, str] | None = None) -> Iterator[PostgresCluster]:
    """A throwaway cluster for the block's duration."""
    cluster = start_postgres(settings)
    try:
        yield cluster
    finally:
        cluster.stop()


# ------------------------------------------------------------------------------------------------------- Ray
@dataclass
class RayCluster:
    """A Ray head and worker nodes on 127.0.0.1, each a `ray start --block` in its own process group."""

    address: str
    temp_dir: Path
    env: dict[str, str]
    _nodes: list[subprocess.Popen]

    def stop(self) -> None:
        """End every node this cluster started and the processes below them (Ray's workers start sessions of
        their own, so a process group is not enough), by pid; then remove the temp dir."""
        below = {pid for node in self._nodes for pid in _descendants(node.pid)}
        for node in reversed(self._nodes):
            _end_group(node, signal.SIGTERM)
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and any(node.poll() is None for node in self._nodes):
            time.sleep(0.2)
        for node in self._nodes:
            _end_group(node, signal.SIGKILL)
            with contextlib.suppress(subprocess.TimeoutExpired):
                node.wait(timeout=5)
        for pid in below:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.kill(pid, signal.SIGKILL)
        shutil.rmtree(self.temp_dir, ignore_errors=True)


def _descendants(root: int) -> set[int]:
    """Every process below pid `root` (from /proc; empty where there is none)."""
    parents: dict[int, int] = {}
    for entry in Path("/proc").glob("[0-9]*"):
        with contextlib.suppress(OSError, IndexError, ValueError):
            parents[int(entry.name)] = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
    found, frontier = set(), [root]
    while frontier:
        parent = frontier.pop()
        kids = [pid for pid, ppid in parents.items() if ppid == parent and pid not in found]
        found.update(kids)
        frontier += kids
    return found


def _end_group(process: subprocess.Popen, sig: int) -> None:
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(process.pid, sig)


def _ray_bin() -> str:
    found = Path(sys.executable).with_name("ray")
    return str(found) if found.exists() else (shutil.which("ray") or "ray")


def start_ray(worker_nodes: int = 1, cpus_per_node: int = 1, wait_s: float = RAY_START_S) -> RayCluster:
    """A head and `worker_nodes` worker nodes on 127.0.0.1 with `cpus_per_node` CPUs each, no dashboard, the
    Ray auth token in the cluster's own temp dir (RAY_AUTH_TOKEN_PATH in `env`, for every process that joins)."""
    temp_dir = Path(tempfile.mkdtemp(prefix="cbray-"))  # short: Ray's socket paths must fit 107 bytes
    port = free_port()
    address = f"127.0.0.1:{port}"
    token = temp_dir / "auth_token"
    token.write_text(secrets.token_hex(32))  # Ray's own token form: 256 random bits in hex
    token.chmod(0o600)
    env = {**os.environ, "RAY_AUTH_TOKEN_PATH": str(token), "RAY_USAGE_STATS_ENABLED": "0"}
    common = ["--node-ip-address", "127.0.0.1", "--num-cpus", str(cpus_per_node), "--disable-usage-stats",
              "--block"]
    argvs = [[_ray_bin(), "start", "--head", "--port", str(port), "--include-dashboard", "false",
              "--dashboard-port", str(free_port()),
              "--temp-dir", str(temp_dir), *common]]
    argvs += [[_ray_bin(), "start", "--address", address, *common] for _ in range(worker_nodes)]
    # Ports Ray fixes by default (two nodes on one host, or a cluster beside this one, would collide on them).
    argvs = [[*argv, "--dashboard-agent-listen-port", str(free_port())] for argv in argvs]
    cluster = RayCluster(address, temp_dir, env, [])
    try:
        for index, argv in enumerate(argvs):
            log = open(temp_dir / f"node{index}.log", "w")  # noqa: SIM115 - the node writes it while it runs
            cluster._nodes.append(subprocess.Popen(argv, env=env, stdout=log, stderr=subprocess.STDOUT,
                                                   stdin=subprocess.DEVNULL, start_new_session=True))
            _wait_nodes(cluster, index + 1, wait_s)
    except BaseException:
        cluster.stop()
        raise
    return cluster


_COUNT_NODES = ("import ray, sys; ray.init(address=sys.argv[1], logging_level='ERROR', log_to_driver=False);"
                "print(sum(1 for n in ray.nodes() if n['Alive']))")


def _wait_nodes(cluster: RayCluster, count: int, wait_s: float) -> None:
    """Wait until `count` nodes are alive (RuntimeError with the node logs when they do not come up)."""
    deadline = time.monotonic() + wait_s
    while time.monotonic() < deadline:
        if any(node.poll() is not None for node in cluster._nodes):
            break
        try:
            probe = subprocess.run([sys.executable, "-c", _COUNT_NODES, cluster.address], env=cluster.env,
                                   capture_output=True, text=True, timeout=30)
        except subprocess.TimeoutExpired:
            continue
        if probe.returncode == 0 and probe.stdout.strip().splitlines()[-1:] == [str(count)]:
            return
        time.sleep(1.0)
    logs = " | ".join(p.read_text()[-800:] for p in sorted(cluster.temp_dir.glob("node*.log")))
    raise RuntimeError(f"the Ray cluster at {cluster.address} did not reach {count} nodes: {logs}")


@contextlib.contextmanager
def ray_cluster(worker_nodes: int = 1, cpus_per_node: int = 1) -> Iterator[RayCluster]:
    """A local Ray cluster for the block's duration."""
    cluster = start_ray(worker_nodes, cpus_per_node)
    try:
        yield cluster
    finally:
        cluster.stop()
