"""`cbfsac train`: SAC updates from the replay buffer, published as policy versions."""

from __future__ import annotations

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from cbfsac_cli import __version__
from cbfsac_cli.cli.state import (
    AppState,
    command_line,
    policy_option,
    zcbf_controller,
)
from cbfsac_cli.modes import ControllerName

# The store (SQLAlchemy), the worlds (scipy), torch and the episode machinery are imported inside the commands:
# `cbfsac --help` stays fast.


def train_command(
    ctx: typer.Context,
    controller: ControllerName = typer.Option(ControllerName.mpc, "--controller",
                                              help="Whose transitions to learn from."),
    updates: int | None = typer.Option(None, "--updates", min=1,
                                       help="SAC updates per round (default sac.updates_per_episode)."),
    policy: str = typer.Option("latest", "--policy", metavar="latest|VERSION|new",
                               help="Continue this version (latest for the controller), or start a new agent."),
    watch: bool = typer.Option(False, "--watch", help="Keep polling the store: a round each --every new tuples."),
    every: int | None = typer.Option(None, "--every", min=1, metavar="N_r",
                                     help="New transitions per asynchronous round (default train.retrain_every)."),
    poll: float = typer.Option(2.0, "--poll", min=0.05, help="Seconds between polls in --watch."),
    seed: int | None = typer.Option(None, "--seed", help="Seed of the mini-batch draws (and of a new agent)."),
    threads: int = typer.Option(1, "--threads", min=1, help="Torch threads for the SAC updates."),
) -> None:
    """Train the SAC alpha policy from the replay buffer and publish a new policy version.

    Without --watch: one round now. With --watch (the asynchronous mode): a round each time N_r new
    transitions have landed, until Ctrl-C; collectors with --policy latest pick up each new version.
    """
    from cbfsac_cli.runtime import params
    from cbfsac_cli.runtime.learning.learner import limit_threads
    from cbfsac_cli.runtime.learning.train import train_once
    from cbfsac_cli.runtime.learning.train import watch as watch_loop
    from cbfsac_cli.runtime.policy import LATEST, has_policy
    from cbfsac_cli.store import runs
    from cbfsac_cli.store.engine import display_url

    limit_threads(threads)

    state: AppState = ctx.obj
    name = zcbf_controller(controller)
    engine = state.store()
    if policy == LATEST and not has_policy(engine, name):
        policy = "new"  # the first round for this controller starts a fresh agent
    if policy not in (LATEST, "new"):
        policy = policy_option(policy)
    cfg = state.config
    defaults = params.training_defaults(cfg)
    rounds_updates = updates or defaults.updates_per_episode
    run_id = runs.start_learner_run(engine, "train", command_line(), cfg.to_json(), __version__, name)
    console = Console()
    status, reason = "interrupted", None
    try:
        if not watch:
            with Progress(TextColumn("SAC updates"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                          console=console) as bar:
                task = bar.add_task("train", total=rounds_updates)
                published = train_once(engine, cfg, name, rounds_updates, policy, seed, run_id,
                                       on_update=lambda k: bar.update(task, completed=k))
            _print_round(console, published)
        else:
            n_r = every or defaults.retrain_every
            console.print(f"watching {display_url(engine)}: a round of {rounds_updates} updates every "
                          f"{n_r} new transitions (Ctrl-C stops)")
            watch_loop(engine, cfg, name, n_r, rounds_updates, policy, seed, run_id, poll,
                       on_round=lambda p: _print_round(console, p))
        status = "done"
    except KeyboardInterrupt:
        status = "done"
        console.print("stopped: every published version is in the store")
    except Exception as exc:
        status, reason = "failed", runs.failure_reason(exc)
        raise
    finally:
        runs.end_run(engine, run_id, status, reason=reason)


def _print_round(console: Console, published) -> None:  # noqa: ANN001 - runtime.learning.train.Published
    m = published.result.metrics
    console.print(f"policy v{published.version} (parent {published.parent}): {published.result.updates} updates on "
                  f"{published.result.window} tuples; critic loss {m.get('qf1_loss', float('nan')):.4g}, "
                  f"actor loss {m.get('actor_loss', float('nan')):.4g}, beta {m.get('beta', float('nan')):.3g}")
