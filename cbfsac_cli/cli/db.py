"""`cbfsac db ...`: create or migrate the experience store, and show what it holds."""

from __future__ import annotations

from typing import TYPE_CHECKING

import typer
from rich.console import Console
from rich.table import Table

from cbfsac_cli.cli.state import hint
from cbfsac_cli.errors import CbfsacError, SchemaError, UsageError

# The store (SQLAlchemy, Alembic) and the world set (numpy, scipy) are imported inside the functions:
# `cbfsac --help` stays fast.
if TYPE_CHECKING:
    from sqlalchemy import Engine

    from cbfsac_cli.store import StoreStats

app = typer.Typer(help="Create, migrate and inspect the experience store (--db URL).", no_args_is_help=True)


def run_upgrade(url: str) -> tuple[str | None, str | None]:
    """Migrate the store at `url` to head (creating it when new); (revision before, revision after)."""
    from cbfsac_cli.store import make_engine, upgrade
    from cbfsac_cli.store.engine import user_errors

    with user_errors(url):
        engine = make_engine(url)
        try:
            return upgrade(engine)
        finally:
            engine.dispose()


def upgrade_message(url: str, before: str | None, after: str | None) -> str:
    """One line saying what `db upgrade` did."""
    from cbfsac_cli.store.engine import display_url

    where = display_url(url)
    if before == after:
        return f"store {where} is already at revision {after}"
    return f"store {where}: {before or 'empty'} -> {after}"


def collect_stats(url: str) -> StoreStats:
    """Stats of the store at `url`; raises SchemaError (naming `cbfsac db upgrade`) unless it is at head."""
    from cbfsac_cli.store import store_stats
    from cbfsac_cli.store.schema import open_store

    engine = open_store(url)  # raises SchemaError for a missing, empty or old store
    try:
        return store_stats(engine)
    finally:
        engine.dispose()


def _policy_line(stats: StoreStats) -> str:
    """One line describing the newest policy."""
    policy = stats.latest_policy
    if policy is None:
        return "none"
    return (
        f"v{policy.version}: controller {policy.controller or '-'}, {policy.transitions_seen:,} transitions"
        f" seen, saved {policy.created_at:%Y-%m-%d %H:%M} UTC"
    )


def stats_tables(stats: StoreStats) -> list[Table]:
    """The rich tables `db stats` prints: store summary, row counts, world sets."""
    from cbfsac_cli import worldset

    own = _own_world_count()
    imported = sum(count for _, count in stats.world_sets)
    summary = Table(title=f"store {stats.url}", show_header=False)
    summary.add_column("what", style="cyan")
    summary.add_column("value")
    summary.add_row("schema revision", f"{stats.revision} (code head {stats.head})")
    summary.add_row("latest policy", _policy_line(stats))
    summary.add_row("runs", ", ".join(f"{n} {status}" for status, n in stats.run_statuses.items()) or "none")
    summary.add_row("usable worlds", f"{(own or 0) + imported} ({own or 0} built in + {imported} imported)")
    counts = Table(title="rows per table")
    counts.add_column("table", style="cyan")
    counts.add_column("rows", justify="right")
    for name, count in stats.row_counts.items():
        counts.add_row(name, f"{count:,}")
    sets = Table(title="world sets")
    sets.add_column("set", style="cyan")
    sets.add_column("worlds", justify="right")
    sets.add_column("where")
    # The project's own set is package data, not rows of the store, yet every world spec can name it.
    shown = "missing" if own is None else str(own)
    sets.add_row(worldset.OWN_SET, shown, "built in")
    sets.add_row(worldset.DYNAMIC_SET, shown, "built in (own's grids, moving obstacles)")
    for name, count in stats.world_sets:
        sets.add_row(name, str(count), "imported")
    return [summary, counts, sets]


def _own_world_count() -> int | None:
    """Worlds of the project's own set; None when its files are missing (the store is still worth showing)."""
    from cbfsac_cli import worldset

    try:
        return worldset.project_world_count()
    except CbfsacError:
        return None


@app.command("upgrade")
def upgrade_command(ctx: typer.Context) -> None:
    """Create the store or migrate it to the schema this version of cbfsac needs."""
    url: str = ctx.obj.db_url
    before, after = run_upgrade(url)
    Console().print(upgrade_message(url, before, after), soft_wrap=True)  # one line, a long URL unbroken


@app.command("stamp")
def stamp_command(
    ctx: typer.Context,
    revision: str = typer.Argument(..., metavar="REVISION",
                                   help="The revision the store's tables are at (the error that sent you here "
                                        "names it)."),
) -> None:
    """Record the schema revision of a store that lost its version row (its tables must match it); no migration.

    `cbfsac db stats` or any other command names the revision to stamp when a store needs this.
    """
    from cbfsac_cli.store.engine import display_url, user_errors
    from cbfsac_cli.store.schema import head_revision, stamp

    url: str = ctx.obj.db_url
    engine = _open_unchecked(url)
    try:
        with user_errors(url):
            stamp(engine, revision)
    finally:
        engine.dispose()
    then = "" if revision == head_revision() else f"; run `cbfsac db upgrade` to migrate it to {head_revision()}"
    Console().print(hint(ctx, f"store {display_url(url)} stamped at revision {revision}{then}"), soft_wrap=True,
                    markup=False)


def _open_unchecked(url: str) -> Engine:
    """An engine on an existing store whatever its revision (stamp repairs the revision itself)."""
    from cbfsac_cli.store import make_engine
    from cbfsac_cli.store.engine import display_url, sqlite_file

    engine = make_engine(url)
    path = sqlite_file(url)
    if path is not None and not path.exists():
        raise SchemaError(f"store {display_url(url)} does not exist: nothing to stamp")
    return engine


@app.command("prune")
def prune_command(
    ctx: typer.Context,
    keep_policies: int | None = typer.Option(None, "--keep-policies", metavar="N", min=1,
                                             help="Keep the weights of the newest N policy versions per "
                                                  "controller; older versions keep only their metadata."),
    keep_transitions: int | None = typer.Option(None, "--keep-transitions", metavar="N", min=0,
                                                help="Keep the newest N transitions of the replay buffer."),
    dry_run: bool = typer.Option(False, "--dry-run", help="Only say what would go and how many bytes."),
    full: bool = typer.Option(False, "--full", help="PostgreSQL: VACUUM FULL the pruned tables, giving their "
                                                    "bytes back to the file system (locks them while it runs; "
                                                    "without it the space is reused by later writes)."),
) -> None:
    """Bound the store's growth: drop old policy weights and old transitions (a policy version is ~3 MB).

    Examples:
      cbfsac db prune --keep-policies 5 --dry-run
      cbfsac db prune --keep-policies 5 --keep-transitions 100000
    """
    from cbfsac_cli.store.prune import prune

    if keep_policies is None and keep_transitions is None:
        raise UsageError("say what to prune: --keep-policies N and/or --keep-transitions N")
    engine = ctx.obj.store()
    try:
        result = prune(engine, keep_policies, keep_transitions, dry_run, full)
    finally:
        engine.dispose()
    verb = "would drop" if result.dry_run else "dropped"
    line = (f"{verb} the weights of {result.policies} policy versions ({_mb(result.policy_bytes)}) and "
            f"{result.transitions:,} transitions (~{_mb(result.transition_bytes)})")
    if not result.dry_run and result.file_bytes_before is not None and result.file_bytes_after is not None:
        what = "store file" if engine.dialect.name == "sqlite" else "pruned tables on disk"
        line += f"; {what} {_mb(result.file_bytes_before)} -> {_mb(result.file_bytes_after)}"
    Console().print(line)


def _mb(n: int) -> str:
    return f"{n / 1e6:.1f} MB"


@app.command("stats")
def stats_command(ctx: typer.Context) -> None:
    """Show row counts per table, world sets, the latest policy and the schema revision."""
    console = Console()
    for table in stats_tables(collect_stats(ctx.obj.db_url)):
        console.print(table)
