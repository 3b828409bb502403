"""The `cbfsac` command line: global options, command groups, and one-line errors."""

from __future__ import annotations

import signal
import sys
from pathlib import Path
from typing import NoReturn

import typer
from typer.core import TyperGroup

from cbfsac_cli import __version__
from cbfsac_cli.cli import (
    collect_cmd,
    compare_cmd,
    config_cmd,
    db,
    eval_cmd,
    policy_cmd,
    report,
    runs_cmd,
    sweep_cmd,
    train_cmd,
    worlds,
)
from cbfsac_cli.cli.state import AppState, carry_db, given_db
from cbfsac_cli.errors import CbfsacError

# Every command module imports its heavy parts (SQLAlchemy, pandas, torch, PyBullet...) inside its functions, so
# `cbfsac --help` answers at once; tests/cli/test_cli_startup.py holds them to it.

HELP = """\
cbfsac: safe, not timid, robot navigation.

A Zeroing Control Barrier Function (ZCBF) filters a ground robot's low-level control (MPC or PD); a Soft
Actor-Critic policy adapts the barrier's class-K parameter alpha at run time. Everything runs headless in
PyBullet on BARN worlds; experience, policies and results live in one SQL store (SQLite by default).

Typical session:

\b
  cbfsac db upgrade                               create / migrate the store
  cbfsac worlds list test                         the project's 50 test worlds
  cbfsac collect --controller mpc --worlds train  episodes -> replay buffer (+ SAC updates)
  cbfsac eval --controller mpc --cbf sac --worlds test --trials 5
  cbfsac sweep --controller mpc --steps 5         constant alpha: collisions vs deadlock
  cbfsac compare 3 7                              run 7 against run 3, pair by pair
  cbfsac report --out report/                     Table I, figures, HTML

Config: defaults in configs/default.toml; overlay with --config FILE (repeatable) and --set key.path=value.
"""

#: The options of `cbfsac` itself, which go before the command.
GLOBAL_OPTIONS: frozenset[str] = frozenset({"--db", "--config", "--set", "--version"})
#: Click's usage error (a missing or unknown option): the base class of typer.BadParameter (Typer vendors Click).
_CLICK_USAGE_ERROR: type[Exception] = next(c for c in typer.BadParameter.__mro__ if c.__name__ == "UsageError")


class _Group(TyperGroup):
    """Turns a CbfsacError raised by any command (or a database failure of the user's store) into one line on
    stderr and its exit code, no traceback."""

    def invoke(self, ctx: typer.Context):  # noqa: ANN201 - the framework's signature
        try:
            return super().invoke(ctx)
        except CbfsacError as exc:
            _fail(ctx, exc)
        except KeyboardInterrupt:
            # Typer turns it into a silent exit 130; say what happened (commands that keep work say more).
            typer.echo("interrupted", err=True)
            raise typer.Exit(130) from None
        except typer.BadParameter as exc:
            # A value out of range or of the wrong type (`--trials 0`): one line in the same style as the
            # project's own checks (`--workers 0` answered so, `--trials 0` with four lines of usage).
            where = exc.ctx.command_path if exc.ctx is not None else "cbfsac"
            typer.echo(f"error: {exc.format_message()} (see `{where} --help`)", err=True)
            raise typer.Exit(2) from None
        except _CLICK_USAGE_ERROR as exc:
            option = getattr(exc, "option_name", None)
            if option not in GLOBAL_OPTIONS or exc.ctx is None or exc.ctx.parent is None:
                raise
            # `cbfsac eval --db URL`: the option exists, before the command.
            command = exc.ctx.command_path
            typer.echo(f"error: {option} is an option of cbfsac itself: put it before the command, "
                       f"`cbfsac {option} ... {command.removeprefix('cbfsac ')} ...`", err=True)
            raise typer.Exit(2) from None
        except Exception as exc:  # the store failing mid-command (server gone, damaged file): one line too
            error = _store_failure(ctx, exc)
            if error is None:
                raise
            _fail(ctx, error)


def _store_failure(ctx: typer.Context, exc: Exception) -> CbfsacError | None:
    """The one-line error for SQLAlchemy's DBAPIError on the user's store, None for anything else. SQLAlchemy is
    only looked up, never imported: an exception of its can only come from a command that has loaded it."""
    sqlalchemy_exc = sys.modules.get("sqlalchemy.exc")
    if sqlalchemy_exc is None or not isinstance(exc, sqlalchemy_exc.DBAPIError) or not isinstance(ctx.obj, AppState):
        return None
    from cbfsac_cli.store.engine import store_error

    return store_error(exc, ctx.obj.db_url)


def _fail(ctx: typer.Context, exc: CbfsacError) -> NoReturn:
    """Print the error's one line, its suggested commands carrying the user's --db, and exit with its code."""
    typer.echo(f"error: {carry_db(str(exc), given_db(ctx))}", err=True)
    raise typer.Exit(exc.exit_code) from None


app = typer.Typer(cls=_Group, help=HELP, no_args_is_help=True, rich_markup_mode=None, add_completion=False,
                  pretty_exceptions_enable=False)
app.add_typer(config_cmd.app, name="config")
app.command("collect")(collect_cmd.collect_command)
app.command("train")(train_cmd.train_command)
app.command("eval")(eval_cmd.eval_command)
app.command("sweep")(sweep_cmd.sweep_command)
app.command("compare")(compare_cmd.compare_command)
app.command("report")(report.report_command)
app.add_typer(policy_cmd.app, name="policy")
app.add_typer(db.app, name="db")
app.add_typer(worlds.app, name="worlds")
app.add_typer(runs_cmd.app, name="runs")


def _version(value: bool) -> None:
    if value:
        typer.echo(f"cbfsac {__version__}")
        raise typer.Exit()


@app.callback()
def main_options(
    ctx: typer.Context,
    db: str = typer.Option("sqlite:///cbfsac.db", "--db", envvar="CBFSAC_DB", metavar="URL",
                           help="SQLAlchemy URL of the experience store (PostgreSQL works for many machines)."),
    config: list[Path] = typer.Option([], "--config", metavar="FILE",
                                      help="TOML overlay on configs/default.toml; repeatable, later wins."),
    set_: list[str] = typer.Option([], "--set", metavar="KEY.PATH=VALUE",
                                   help="Override one config value, e.g. --set sac.lr=1e-4; repeatable."),
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                 help="Print the version and exit."),
) -> None:
    ctx.obj = AppState(db_url=db, config_files=list(config), overrides=list(set_))



def _terminate(signum: int, frame: object) -> None:
    """SIGTERM ends a command the way Ctrl-C does: finished work kept, the run marked interrupted."""
    raise KeyboardInterrupt


def main() -> None:
    """Console-script entry point."""
    signal.signal(signal.SIGTERM, _terminate)
    try:
        app()
    except KeyboardInterrupt:
        typer.echo("interrupted", err=True)
        sys.exit(130)


if __name__ == "__main__":
    main()
