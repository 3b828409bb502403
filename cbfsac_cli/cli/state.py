"""What the global options resolve to, handed to every command through Typer's context object."""

from __future__ import annotations

import os
import re
import shlex
import sys
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from enum import StrEnum
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

from cbfsac_cli.errors import UsageError
from cbfsac_cli.modes import ZCBF_CONTROLLERS, ControllerName, has_zcbf

# Heavy modules (pydantic through the config, the store, the runtime) are imported where used: `--help` stays fast.
if TYPE_CHECKING:
    from sqlalchemy.engine import Engine

    from cbfsac_cli.config import Config
    from cbfsac_cli.runtime.execution.executor import ExecutorSpec
    from cbfsac_cli.runtime.execution.pool import WorkerSetup


@dataclass
class AppState:
    """Global options: the store URL, config overlays and --set overrides (config resolved on first use)."""

    db_url: str
    config_files: list[Path] = field(default_factory=list)
    overrides: list[str] = field(default_factory=list)
    robot: str | None = None
    _engine: Engine | None = field(default=None, init=False, repr=False)

    @cached_property
    def config(self) -> Config:
        from cbfsac_cli.config import load_config

        return load_config(self.config_files, self.overrides, robot=self.robot)

    def with_robot(self, robot: str | None) -> Config:
        """The config for a command's own `--robot` choice (None keeps the global one)."""
        if robot is None or robot == self.robot:
            return self.config
        from cbfsac_cli.config import load_config

        return load_config(self.config_files, self.overrides, robot=robot)

    def store(self, create: bool = False) -> Engine:
        """The command's one store object (an Engine on --db), opened on first use and passed down from there;
        create: make and migrate a new store (a command that writes), else the store must exist and be current
        (SchemaError). Opened once per command: a later call returns the same object."""
        if self._engine is None:
            from cbfsac_cli.store import schema

            self._engine = schema.open_store(self.db_url, create=create)
        return self._engine

    def worker_setup(self, robots: Iterable[str], policies: Mapping[int, bytes] | None = None,
                     gui: bool = False) -> WorkerSetup:
        """What a run's workers get: each robot's config resolved now, once (workers never read config files)."""
        from cbfsac_cli.runtime.execution.pool import WorkerSetup

        return WorkerSetup(configs={r: self.with_robot(r) for r in sorted(set(robots))},
                           policies=dict(policies or {}), gui=gui)


def check_workers(workers: int, gui: bool = False) -> None:
    """Refuse what the pool cannot honour (--workers itself is >= 1 by its option's range); for several workers,
    start their fork server now, so its imports overlap the command's own set-up (store, worlds, policies)
    instead of following it."""
    from cbfsac_cli.errors import UsageError

    if gui and workers != 1:
        raise UsageError("--gui needs --workers 1 (one window, in this process)")
    if gui:
        from cbfsac_cli.sim.display import display_problem

        problem = display_problem()  # PyBullet would print "cannot connect to X server" and hang
        if problem is not None:
            raise UsageError(f"--gui: {problem}")
    if workers > 1:
        from cbfsac_cli.runtime.execution.worker_start import prepare_workers

        prepare_workers()


class ExecutorName(StrEnum):
    local = "local"
    ray = "ray"


def workers_option() -> Any:  # noqa: ANN401 - a Typer OptionInfo
    return typer.Option(None, "--workers", min=1, help="Worker processes, each its own PyBullet client (local: "
                        "default 1), or episodes in flight on Ray (default: the cluster's CPUs).")


def executor_option() -> Any:  # noqa: ANN401
    return typer.Option(ExecutorName.local, "--executor", help="Where episodes run: local worker processes, or "
                        "a Ray cluster (docs/many-machines.md).")


def ray_address_option() -> Any:  # noqa: ANN401
    return typer.Option(None, "--ray-address", metavar="HOST:PORT|auto",
                        help="The Ray head for --executor ray [default: RAY_ADDRESS; neither: a private Ray "
                        "instance on this machine for the command].")


def executor_spec(executor: ExecutorName, workers: int | None, ray_address: str | None,
                  gui: bool = False) -> ExecutorSpec:
    """What --executor, --workers and --ray-address ask for, checked; for local workers, their fork server is
    started now (check_workers). RAY_ADDRESS is read only for --executor ray, as ray.init reads it."""
    from cbfsac_cli.errors import UsageError

    if executor is ExecutorName.local:
        if ray_address is not None:
            raise UsageError("--ray-address goes with --executor ray")
        cpus = os.cpu_count() or 1
        if workers is not None and workers > cpus:  # more would only share the cores (and slow the MPC's budget)
            typer.echo(f"note: --workers {workers}: this machine has {cpus} CPUs; running {cpus} local workers",
                       err=True)
            workers = cpus
        check_workers(workers or 1, gui)  # first: the fork server's imports overlap everything after
    from cbfsac_cli.runtime.execution.executor import ExecutorSpec

    if executor is ExecutorName.local:
        return ExecutorSpec("local", workers, None)
    if gui:
        raise UsageError("--gui opens a window in this process: use --executor local --workers 1")
    address = ray_address or os.environ.get("RAY_ADDRESS") or None
    if address is not None:
        from cbfsac_cli.runtime.execution.ray_executor import check_address_form

        check_address_form(address)
    return ExecutorSpec("ray", workers, address)


def command_line() -> str:
    """The command as the user typed it, stored with each run, with any store password masked."""
    from cbfsac_cli.store.engine import masked_passwords

    return masked_passwords(shlex.join(["cbfsac", *sys.argv[1:]]))


# `cbfsac <command>` where a message suggests one; "cbfsac.db" or "cbfsac_cli" never match.
_SUGGESTED = re.compile(r"(?<![\w./-])cbfsac (?=(?:db|worlds|eval|collect|train|policy|report|sweep|config)\b)")


def given_db(ctx: typer.Context) -> str | None:
    """The --db URL the user typed on the command line; None for the default or CBFSAC_DB (a command printed
    in the same shell reaches that store without help)."""
    root = ctx.find_root()
    source = root.get_parameter_source("db")
    return root.params.get("db") if source is not None and source.name == "COMMANDLINE" else None


def hint(ctx: typer.Context, text: str) -> str:
    """`text` (a note that suggests `cbfsac ...` commands) carrying the --db the user gave; for output that is
    not an error (errors get this in cli/main.py)."""
    return carry_db(text, given_db(ctx))


def carry_db(text: str, db_url: str | None) -> str:
    """Every `cbfsac <command>` suggested in `text` with `--db URL` inserted, so it works as printed on the store
    the user named. The password stays masked: a secret is never printed, even in a command to copy."""
    if not db_url:
        return text
    from cbfsac_cli.store.engine import display_url

    return _SUGGESTED.sub(lambda _: f"cbfsac --db {shlex.quote(display_url(db_url))} ", text)


def zcbf_controller(controller: ControllerName) -> str:
    """The name of a controller that a ZCBF filters (collect and train learn its alpha); the DWA is refused."""
    if not has_zcbf(controller):
        raise UsageError(f"--controller {controller.value} has no ZCBF, so no alpha to learn: "
                         f"use {' or '.join(ZCBF_CONTROLLERS)}")
    return controller.value


def policy_option(policy: str) -> str:
    """--policy of collect and train: latest, random or a version number (as text)."""
    if policy in ("latest", "random"):
        return policy
    try:
        return str(int(policy))
    except ValueError:
        raise UsageError(f"--policy must be latest, random or a version number, not {policy!r}") from None
