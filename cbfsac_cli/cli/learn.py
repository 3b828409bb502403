"""`cbfsac collect`, `cbfsac train` and `cbfsac policy`: experience in, SAC policy versions out."""

from __future__ import annotations

import json
from enum import StrEnum
from pathlib import Path

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from cbfsac_cli import __version__
from cbfsac_cli.cli.outputs import output_file, write_with
from cbfsac_cli.cli.state import (
    AppState,
    ExecutorName,
    command_line,
    executor_option,
    executor_spec,
    ray_address_option,
)
from cbfsac_cli.config_paths import available_robots
from cbfsac_cli.errors import UsageError
from cbfsac_cli.modes import ControllerName, Outcome

# The store (SQLAlchemy), the worlds (scipy), torch and the episode machinery are imported inside the commands:
# `cbfsac --help` stays fast.

policy_app = typer.Typer(help="Inspect and export SAC policy versions.", no_args_is_help=True)


def _controller(controller: ControllerName) -> str:
    if controller is ControllerName.dwa:
        raise UsageError("--controller dwa has no ZCBF, so no alpha to learn: use mpc or pd")
    return controller.value


class ProtocolName(StrEnum):
    """When `collect` trains: beside the episodes (async) or between them (sync)."""

    async_ = "async"
    sync = "sync"


def _policy_option(policy: str) -> str:
    if policy in ("latest", "random"):
        return policy
    try:
        return str(int(policy))
    except ValueError:
        raise UsageError(f"--policy must be latest, random or a version number, not {policy!r}") from None


def collect_command(
    ctx: typer.Context,
    controller: ControllerName = typer.Option(ControllerName.mpc, "--controller", help="mpc or pd."),
    worlds: str = typer.Option("train", "--worlds", metavar="SPEC", help="World spec (default: the 40 train worlds)."),
    episodes_per_world: int | None = typer.Option(None, "--episodes-per-world", min=1,
                                                  help="Episodes per world (default train.episodes_per_world, 5)."),
    policy: str = typer.Option("latest", "--policy", metavar="latest|VERSION|random",
                               help="Policy to act with (stochastic); random acts uniformly until the first update."),
    updates: int | None = typer.Option(None, "--updates-per-episode", min=0,
                                       help="SAC updates after each terminal state (default sac.updates_per_episode, "
                                       "500); 0 only collects."),
    workers: int | None = typer.Option(None, "--workers", min=1,
                                       help="Worker processes, each its own PyBullet client (local: default 1), "
                                       "or episodes in flight on Ray (default: the cluster's CPUs); while "
                                       "training, episodes run in waves of this many, all with the newest policy."),
    executor: ExecutorName = executor_option(),
    ray_address: str | None = ray_address_option(),
    seed: int = typer.Option(0, "--seed", help="Base seed of episodes and training."),
    robot: str = typer.Option("jackal", "--robot", help=f"Robot profile: {', '.join(available_robots())}."),
    gui: bool = typer.Option(False, "--gui", help="Open the PyBullet window (needs --workers 1)."),
    threads: int = typer.Option(1, "--threads", min=1, help="Torch threads for the SAC updates."),
    protocol: ProtocolName = typer.Option(
        ProtocolName.async_, "--protocol",
        help="async: a learner process trains beside the episodes (one core each), K updates owed per finished "
        "episode, a version per round of K, each episode acting with the newest version when it starts; the "
        "final policy has had exactly episodes x K updates, and which version each episode acted with is "
        "recorded, but the versions' weights and which episodes act with which version depend on timing: not "
        "reproducible. sync: the paper's loop as written, K updates after each terminal state (each wave), "
        "then the next episode: reproducible; episodes and updates never overlap."),
    max_lag: int = typer.Option(1, "--max-lag", min=0, metavar="EPISODES",
                                help="async: an episode starts only once the learner owes updates for at most "
                                "this many finished episodes (1: the next episode runs while the learner pays "
                                "for the last; 0: each episode acts with the version paid for all before it)."),
) -> None:
    """Run SAC episodes, log every transition to the replay buffer and (by default) train as they run.

    The paper's protocol: 40 train worlds x 5 episodes, 500 SAC updates per terminal state. By default
    (--protocol async) a learner process runs the updates beside the episodes and publishes a version per
    episode's worth, which the next episode starting acts with; --protocol sync trains between episodes.
    Ctrl-C keeps every finished episode and every published version (the asynchronous learner first publishes
    the updates it ran since its last version).
    """
    from cbfsac_cli.runtime import params
    from cbfsac_cli.runtime import worlds as world_runtime
    from cbfsac_cli.runtime.collect import CollectPlan
    from cbfsac_cli.runtime.executor import open_executor
    from cbfsac_cli.runtime.learner import limit_threads
    from cbfsac_cli.runtime.pool import WorkerSetup
    from cbfsac_cli.store import schema

    if protocol is ProtocolName.async_ and updates != 0:
        from cbfsac_cli.runtime.worker_start import prepare_workers

        prepare_workers()  # the learner forks from the fork server: its torch import overlaps the set-up below
    limit_threads(threads)

    state: AppState = ctx.obj
    spec = executor_spec(executor, workers, ray_address, gui)
    name = _controller(controller)
    cfg = state.with_robot(robot)
    engine = schema.open_store(state.db_url, create=True)
    world_list = world_runtime.resolve(worlds, lambda: engine)
    setup = WorkerSetup.of(cfg, gui=gui)
    defaults = params.training_defaults(cfg)
    with open_executor(spec, setup, engine, state.db_url) as pool:  # before the run: a dead cluster leaves none
        plan = CollectPlan(controller=name, worlds=world_list,
                           episodes_per_world=episodes_per_world or defaults.episodes_per_world,
                           policy=_policy_option(policy),
                           updates=defaults.updates_per_episode if updates is None else updates,
                           workers=pool.workers, seed=seed, robot=robot, protocol=protocol.value,
                           threads=threads, max_lag=max_lag)
        _collect_run(engine, cfg, setup, plan, pool, name)


def _collect_run(engine, cfg, setup, plan, pool, name: str) -> None:  # noqa: ANN001
    """One collect run on the executor `pool`, with its progress display and closing summary."""
    from cbfsac_cli.cli.progress import EpisodeProgress
    from cbfsac_cli.runtime import params
    from cbfsac_cli.runtime.collect import collect
    from cbfsac_cli.store import runs

    world_list = plan.worlds
    if plan.updates > 0:  # this collector is the learner: one per controller and store
        run_id = runs.start_learner_run(engine, "collect", command_line(), cfg.to_json(), __version__, name)
    else:
        run_id = runs.start_run(engine, "collect", command_line(), cfg.to_json(), __version__)
    console = Console()
    label = f"collect {name.upper()} SAC"
    total = len(world_list) * plan.episodes_per_world
    status, reason = "interrupted", None
    asynchronous = plan.protocol == "async" and plan.updates > 0
    with EpisodeProgress(console, {label: total}) as progress:
        try:
            on_episode = lambda job, meta: progress.advance(label, meta["outcome"] == Outcome.success)  # noqa: E731
            final = collect(engine, cfg, setup, plan, run_id, executor=pool, on_episode=on_episode,
                            on_round=lambda version, result: progress.progress.console.print(
                                f"policy v{version}: {result.updates} updates on {result.window} tuples, "
                                f"critic loss {result.metrics.get('qf1_loss', float('nan')):.3g}"),
                            on_policy=None if asynchronous else lambda version: progress.progress.console.print(
                                f"acting with policy v{version}, the newest for {name}"),
                            on_learner=_updates_bar(progress, total * plan.updates) if asynchronous else None)
            status = "done"
        except KeyboardInterrupt:
            progress.progress.stop()
            console.print(f"interrupted: finished episodes and published policies are kept (run {run_id})")
            raise typer.Exit(130) from None
        except Exception as exc:
            status, reason = "failed", runs.failure_reason(exc)
            raise
        finally:
            runs.end_run(engine, run_id, status, reason=reason)
    trained = f" after {final.updates} updates" if asynchronous else ""
    console.print(f"collected {final.episodes} episodes, {final.transitions} transitions "
                  f"({', '.join(f'{k} {v}' for k, v in sorted(final.outcomes.items()))}); "
                  f"newest policy: {final.version if final.version is not None else 'none (random actions)'}"
                  f"{trained}")
    if final.unpaid:
        console.print(f"{final.unpaid} updates owed were not run: the store held fewer {name} transitions than a "
                      f"batch of {params.training_defaults(cfg).batch_size}")


def _updates_bar(progress, total: int):  # noqa: ANN001, ANN202 - EpisodeProgress in, a callback out
    """A second bar for the asynchronous learner: SAC updates run of episodes x K, and the newest version."""
    bar = "SAC updates (learner)"
    progress.add_counter(bar, total, note="no version yet")

    def on_learner(message: dict) -> None:  # on the learner's reader thread
        if message["kind"] == "published":
            progress.set_counter(bar, int(message["updates"]),
                                 note=f"v{message['version']}, critic loss {float(message['qf1_loss']):.3g}")

    return on_learner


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
    from cbfsac_cli.runtime.learner import limit_threads
    from cbfsac_cli.runtime.policy import LATEST, has_policy
    from cbfsac_cli.runtime.train import train_once
    from cbfsac_cli.runtime.train import watch as watch_loop
    from cbfsac_cli.store import runs, schema
    from cbfsac_cli.store.engine import display_url

    limit_threads(threads)

    state: AppState = ctx.obj
    name = _controller(controller)
    engine = schema.open_store(state.db_url)
    if policy == LATEST and not has_policy(engine, name):
        policy = "new"  # the first round for this controller starts a fresh agent
    if policy not in (LATEST, "new"):
        policy = _policy_option(policy)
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


def _print_round(console: Console, published) -> None:  # noqa: ANN001 - runtime.train.Published
    m = published.result.metrics
    console.print(f"policy v{published.version} (parent {published.parent}): {published.result.updates} updates on "
                  f"{published.result.window} tuples; critic loss {m.get('qf1_loss', float('nan')):.4g}, "
                  f"actor loss {m.get('actor_loss', float('nan')):.4g}, beta {m.get('beta', float('nan')):.3g}")


@policy_app.command("list")
def policy_list(ctx: typer.Context,
                as_json: bool = typer.Option(False, "--json", help="One JSON object per version.")) -> None:
    """Every stored policy version with its lineage and training metrics."""
    from cbfsac_cli.store import policies, runs, schema

    engine = schema.open_store(ctx.obj.db_url)
    runs.reap_crashed(engine)  # a version's run shows as crashed when its process died
    status = {r.id: r.status for r in runs.list_runs(engine)}
    metas = policies.list_policies(engine)
    if as_json:
        typer.echo(json.dumps([{"version": m.version, "parent": m.parent_version, "controller": m.controller,
                                "transitions_seen": m.transitions_seen, "created_at": m.created_at.isoformat(),
                                "metrics": m.metrics, "run_id": m.run_id, "run_status": status.get(m.run_id)}
                               for m in metas]))
        return
    table = Table(title=f"{len(metas)} policy versions")
    for col in ("version", "parent", "controller", "transitions seen", "created", "critic loss", "run"):
        table.add_column(col, justify="right")
    for m in metas:
        loss = (m.metrics or {}).get("qf1_loss")
        run = "-" if m.run_id is None else f"{m.run_id} ({status.get(m.run_id, '?')})"
        table.add_row(str(m.version), str(m.parent_version or "-"), m.controller or "-", str(m.transitions_seen),
                      m.created_at.strftime("%Y-%m-%d %H:%M:%S"), "-" if loss is None else f"{loss:.4g}", run)
    Console().print(table)


@policy_app.command("export")
def policy_export(
    ctx: typer.Context,
    version: str = typer.Argument(..., metavar="VERSION|latest", help="The policy version to export."),
    out: Path = typer.Option(..., "--out", metavar="FILE.pt2",
                             help="Where to write the exported actor (a torch.export archive, ending in .pt2)."),
) -> None:
    """Write the deterministic actor as a torch.export program (.pt2) mapping raw states s_t, a (B, 9) float32
    batch, to alpha_dot (B, 1); it loads with torch alone: torch.export.load(FILE).module()."""
    from cbfsac_cli.rl.serialize import export_actor
    from cbfsac_cli.runtime.policy import load_agent
    from cbfsac_cli.store import schema

    engine = schema.open_store(ctx.obj.db_url)
    number, agent, meta = load_agent(engine, version)  # a store or version problem is named first
    if out.suffix != ".pt2":  # torch.export.load warns on any other name (and means to refuse it)
        raise UsageError(f"--out {out}: the exported actor is a torch.export archive, name it FILE.pt2")
    output_file(out, "--out")
    blob = export_actor(agent)
    write_with("--out", out, lambda: out.write_bytes(blob))
    Console().print(f"wrote policy v{number} ({meta.controller}) to {out}: input s = [theta, v, a, omega, d_o, "
                    "gamma_d, rho, alpha, h] (raw units, shape (B, 9)), output alpha_dot (B, 1) (deterministic)",
                    markup=False)
