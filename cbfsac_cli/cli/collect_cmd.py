"""`cbfsac collect`: SAC episodes into the replay buffer, with the SAC updates beside or between them."""

from __future__ import annotations

from enum import StrEnum

import typer
from rich.console import Console

from cbfsac_cli import __version__
from cbfsac_cli.cli.state import (
    AppState,
    ExecutorName,
    command_line,
    executor_option,
    executor_spec,
    policy_option,
    ray_address_option,
    zcbf_controller,
)
from cbfsac_cli.config_paths import available_robots
from cbfsac_cli.modes import ControllerName, Outcome

# The store (SQLAlchemy), the worlds (scipy), torch and the episode machinery are imported inside the commands:
# `cbfsac --help` stays fast.


class ProtocolName(StrEnum):
    """When `collect` trains: beside the episodes (async) or between them (sync)."""

    async_ = "async"
    sync = "sync"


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
    from cbfsac_cli.runtime.execution.executor import open_executor
    from cbfsac_cli.runtime.execution.pool import WorkerSetup
    from cbfsac_cli.runtime.learning.collect import CollectPlan
    from cbfsac_cli.runtime.learning.learner import limit_threads

    if protocol is ProtocolName.async_ and updates != 0:
        from cbfsac_cli.runtime.execution.worker_start import prepare_workers

        prepare_workers()  # the learner forks from the fork server: its torch import overlaps the set-up below
    limit_threads(threads)

    state: AppState = ctx.obj
    spec = executor_spec(executor, workers, ray_address, gui)
    name = zcbf_controller(controller)
    cfg = state.with_robot(robot)
    engine = state.store(create=True)
    world_list = world_runtime.resolve(worlds, lambda: engine)
    setup = WorkerSetup.of(cfg, gui=gui)
    defaults = params.training_defaults(cfg)
    with open_executor(spec, setup, engine, state.db_url) as pool:  # before the run: a dead cluster leaves none
        plan = CollectPlan(controller=name, worlds=world_list,
                           episodes_per_world=episodes_per_world or defaults.episodes_per_world,
                           policy=policy_option(policy),
                           updates=defaults.updates_per_episode if updates is None else updates,
                           workers=pool.workers, seed=seed, robot=robot, protocol=protocol.value,
                           threads=threads, max_lag=max_lag)
        _collect_run(engine, cfg, setup, plan, pool, name)


def _collect_run(engine, cfg, setup, plan, pool, name: str) -> None:  # noqa: ANN001
    """One collect run on the executor `pool`, with its progress display and closing summary."""
    from cbfsac_cli.cli.progress import EpisodeProgress
    from cbfsac_cli.runtime import params
    from cbfsac_cli.runtime.learning.collect import collect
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
