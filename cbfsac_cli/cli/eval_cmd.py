"""`cbfsac eval`: run episodes of one controller / ZCBF mode over worlds and trials, record and summarise."""

from __future__ import annotations

import json
import math

import typer
from rich import box
from rich.console import Console
from rich.table import Table
from rich.text import Text

from cbfsac_cli.cli.state import (
    AppState,
    ExecutorName,
    command_line,
    executor_option,
    executor_spec,
    hint,
    ray_address_option,
    workers_option,
)
from cbfsac_cli.config_paths import available_robots
from cbfsac_cli.errors import UsageError
from cbfsac_cli.modes import CbfMode, ControllerName, Outcome, has_zcbf

# The store (SQLAlchemy, pandas), the worlds (scipy) and the episode machinery (PyBullet, torch) are imported
# inside the commands: `cbfsac --help` and `cbfsac eval --help` stay fast.


def eval_command(
    ctx: typer.Context,
    controller: ControllerName | None = typer.Option(None, "--controller", help="Low-level controller [default: mpc]."),
    cbf: CbfMode | None = typer.Option(None, "--cbf", help="ZCBF mode: none, const (alpha from config or --alpha), "
                                       "schedule (alpha from the sensed clearance, zcbf.<ctrl>.schedule_*) or sac "
                                       "(a policy) [default: const; none for dwa]."),
    matrix: bool = typer.Option(False, "--matrix", help="Every row of the paper's Table I on the same worlds and "
                                "seeds: MPC and PD with no ZCBF, constant alpha, the hand schedule and SAC, DWA, "
                                "and MPC SAC on --robot spot (the Jackal-trained policy)."),
    alpha: float | None = typer.Option(None, "--alpha", help="The constant alpha (overrides zcbf.<ctrl>.alpha_const)."),
    policy: str | None = typer.Option(None, "--policy", metavar="latest|VERSION",
                                      help="Policy for --cbf sac (default latest)."),
    worlds: str = typer.Option("test", "--worlds", metavar="SPEC", help="World spec: test, own:0-49, barn:all ..."),
    trials: int = typer.Option(1, "--trials", min=1, help="Episodes per world."),
    workers: int | None = workers_option(),
    executor: ExecutorName = executor_option(),
    ray_address: str | None = ray_address_option(),
    seed: int = typer.Option(0, "--seed", help="Base seed; each (world, trial) derives its own."),
    robot: str = typer.Option("jackal", "--robot", help=f"Robot profile: {', '.join(available_robots())}."),
    resume: bool = typer.Option(False, "--resume", help="Continue the newest identical eval run, skipping "
                                "episodes it already recorded."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object instead of tables."),
    gui: bool = typer.Option(False, "--gui", help="Open the PyBullet window (needs --workers 1)."),
) -> None:
    """Evaluate a controller and ZCBF mode (or, with --matrix, every row of Table I): every world x trial, in
    parallel, recorded as one eval run.

    Ctrl-C keeps every finished episode; the same command with --resume runs only the missing ones.
    """
    state: AppState = ctx.obj
    spec = executor_spec(executor, workers, ray_address, gui)
    if matrix:
        if controller is not None or cbf is not None or alpha is not None or policy is not None or robot != "jackal":
            raise UsageError("--matrix runs every row itself: drop --controller, --cbf, --alpha, --policy, --robot")
        run_matrix(ctx, worlds, trials, seed, spec, resume, as_json, gui)
        return
    controller = controller or ControllerName.mpc
    cbf = cbf or (CbfMode.const if has_zcbf(controller) else CbfMode.none)
    if robot not in available_robots():
        raise UsageError(f"--robot {robot!r}: unknown profile (known: {', '.join(available_robots())})")
    if alpha is not None and cbf is not CbfMode.const:
        raise UsageError("--alpha goes with --cbf const")
    if alpha is not None and not (math.isfinite(alpha) and alpha > 0.0):
        raise UsageError(f"--alpha must be a finite number > 0 (the class-K slope, 1/s), got {alpha:g}")
    if policy is not None and cbf is not CbfMode.sac:
        raise UsageError("--policy goes with --cbf sac")
    if not has_zcbf(controller) and cbf is not CbfMode.none:
        raise UsageError(f"--controller {controller.value} has no ZCBF: use --cbf none (or leave --cbf out)")
    from cbfsac_cli.runtime import worlds as world_runtime

    cfg = state.with_robot(robot)
    engine = state.store(create=True)
    world_list = world_runtime.resolve(worlds, lambda: engine)
    blobs: dict[int, bytes] = {}
    version = None
    if cbf is CbfMode.sac:
        from cbfsac_cli.runtime import policy as stored_policy

        # To act with: a version recorded without a controller passes (its bounds travel with its weights).
        version, blob, _ = stored_policy.resolve(engine, policy, controller.value, option="--policy",
                                                 unrecorded_ok=True)
        blobs[version] = blob
    from cbfsac_cli.runtime.execution import evaluate

    row = evaluate.EvalRow(controller=controller.value, cbf=cbf.value, robot=robot, alpha=alpha,
                           policy_version=version)
    run_rows(state, engine, [row], world_list, trials, seed, spec, resume, as_json, gui, blobs, cfg.to_json())


def run_matrix(ctx: typer.Context, worlds: str, trials: int, seed: int, spec, resume: bool,  # noqa: ANN001
               as_json: bool, gui: bool) -> None:
    """Table I (runtime.execution.evaluate.table_one): all rows on the same worlds and seeds, one eval run, one progress
    display."""
    from cbfsac_cli.runtime import worlds as world_runtime
    from cbfsac_cli.runtime.execution import evaluate

    state: AppState = ctx.obj
    engine = state.store(create=True)
    world_list = world_runtime.resolve(worlds, lambda: engine)
    console = Console(stderr=as_json)
    rows, blobs = evaluate.table_one(engine, on_skip=lambda ctrl, exc: console.print(
        Text(hint(ctx, f"skipping {ctrl.upper()} SAC rows: {exc}"), style="yellow")))
    run_rows(state, engine, rows, world_list, trials, seed, spec, resume, as_json, gui, blobs,
             state.config.to_json())


def run_rows(state: AppState, engine, rows, world_list, trials: int, seed: int, spec,  # noqa: ANN001
             resume: bool, as_json: bool, gui: bool, blobs: dict[int, bytes], config_json: str) -> None:
    """Plan, run (with progress, on the executor `spec` names) and summarise an eval over `rows` (one row, or
    the whole matrix)."""
    from cbfsac_cli.runtime.execution import evaluate
    from cbfsac_cli.runtime.execution.executor import open_executor
    from cbfsac_cli.store import episodes as episode_store

    jobs = evaluate.plan_jobs(rows, world_list, trials, seed)
    sig = evaluate.signature(rows, world_list, trials, seed)
    console = Console(stderr=as_json)
    labels = {(r.controller, r.cbf, r.robot): r.label for r in rows}
    totals = {r.label: len(world_list) * trials for r in rows}
    setup = state.worker_setup({r.robot for r in rows}, blobs, gui)
    # The executor first: a cluster that cannot be reached leaves no run behind.
    with open_executor(spec, setup, engine, state.db_url) as executor:
        plan = evaluate.open_eval_run(engine, jobs, sig, command_line(), config_json, resume)
        before = _done_before(engine, plan.run_id, labels)
        if plan.done_before:
            console.print(f"resuming eval run {plan.run_id}: {plan.done_before} of {plan.total} episodes already "
                          "done")
        run_plan(engine, plan, executor, console, labels, totals, before)
    frame = episode_store.episodes_frame(engine, [plan.run_id])
    report_summary(console, frame, rows, plan.run_id, as_json)


def run_plan(engine, plan, executor, console: Console, labels, totals, before) -> None:  # noqa: ANN001
    """The plan's episodes under one progress display; Ctrl-C says how to finish the run."""
    from cbfsac_cli.cli.progress import EpisodeProgress
    from cbfsac_cli.runtime.execution import evaluate

    with EpisodeProgress(console, totals, before) as progress:
        try:
            evaluate.execute(engine, plan, executor,
                             lambda job, meta: progress.advance(labels[(job.controller, job.cbf, job.robot)],
                                                                meta["outcome"] == Outcome.success))
        except KeyboardInterrupt:
            progress.progress.stop()
            console.print(f"interrupted: finished episodes are kept in eval run {plan.run_id}; "
                          "rerun the same command with --resume to finish it")
            raise typer.Exit(130) from None


def _done_before(engine, run_id: int, labels) -> dict[str, tuple[int, int]]:  # noqa: ANN001
    from cbfsac_cli.store import episodes as episode_store

    frame = episode_store.episodes_frame(engine, [run_id])
    out: dict[str, tuple[int, int]] = {}
    for (ctrl, mode, robot), group in frame.groupby(["controller", "cbf_mode", "robot"]):
        label = labels.get((ctrl, mode, robot))
        if label is not None:
            out[label] = (int((group["outcome"] == Outcome.success).sum()), len(group))
    return out


def report_summary(console: Console, frame, rows, run_id: int, as_json: bool) -> None:  # noqa: ANN001
    """Print the per-row summary (a rich table, or one JSON object)."""
    from cbfsac_cli.runtime.execution import evaluate

    per_row = []
    for r in rows:
        sub = frame[(frame["controller"] == r.controller) & (frame["cbf_mode"] == r.cbf) & (frame["robot"] == r.robot)]
        per_row.append({"row": r.label, **evaluate.summarise(sub)})
    if as_json:
        overall = evaluate.summarise(frame)
        payload = {"eval_run_id": run_id, **overall}
        if len(rows) > 1:
            payload["rows"] = per_row
        typer.echo(json.dumps(payload))
        return
    # Light borders and short headers, as `cbfsac report` prints Table I. A piped run or a log gets 80 columns:
    # the numbers never wrap (rich would otherwise cut them to "0.5..."), a long row label or a two-word header
    # breaks onto a second line instead. Each figure has its 95 % interval over worlds on the line below it.
    worlds = sorted({r["worlds"] for r in per_row})
    over = f"the {worlds[0]} worlds" if len(worlds) == 1 else "each row's worlds"
    table = Table(title=f"eval run {run_id}", box=box.SIMPLE_HEAD, collapse_padding=True, pad_edge=False,
                  caption=f"below each figure: its 95 % interval over {over} (world-clustered bootstrap)")
    table.add_column("Row", justify="left")
    for col in ("N", "Success", "Coll", "Tout", "BARN", "T succ (s)", "Wall (s)"):
        table.add_column(col, justify="right", no_wrap=" " not in col, min_width=9 if col.startswith("T ") else 4)
    for r in per_row:
        table.add_row(r["row"], str(r["episodes"]), *(
            _with_interval(r, key, digits) for key, digits in (("success_rate", 3), ("collision_rate", 3),
                                                               ("timeout_rate", 3), ("mean_barn_score", 3),
                                                               ("mean_sim_time_success", 1))),
            _fmt(r, "mean_wall_time", 2))
    console.print(table)


def _with_interval(row: dict, key: str, digits: int) -> str:
    """The figure, and below it its interval over worlds."""
    from cbfsac_cli.report.render import with_interval

    bounds = row.get(f"{key}_world") or (None, None)
    return with_interval(row[key], *bounds, digits=digits)


def _fmt(row: dict, key: str, digits: int = 3) -> str:
    value = row[key]
    return "-" if value is None else f"{value:.{digits}f}"
