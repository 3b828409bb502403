"""`cbfsac sweep`: constant-alpha ZCBF evaluations over a list of alphas, one resumable eval run per alpha."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import typer
from rich import box
from rich.console import Console
from rich.table import Table

from cbfsac_cli.cli.state import (
    AppState,
    ExecutorName,
    command_line,
    executor_option,
    executor_spec,
    ray_address_option,
    workers_option,
)
from cbfsac_cli.errors import UsageError
from cbfsac_cli.modes import CONTROLLERS, ZCBF_CONTROLLERS, CbfMode, ControllerName, Outcome, has_zcbf

# The store (SQLAlchemy, pandas), the worlds (scipy), the report tables and the episode machinery (PyBullet,
# torch) are imported inside the command: `cbfsac --help` stays fast.

#: Significant digits of the alphas `--steps` generates (0.0559 rather than 0.05590169943749474).
STEP_DIGITS: int = 4
#: The robot profile a sweep runs on.
ROBOT: str = "jackal"


def parse_alphas(text: str) -> list[float]:
    """`0.025,0.05,0.1` -> [0.025, 0.05, 0.1], sorted, duplicates dropped; UsageError naming a bad entry."""
    values = []
    for part in text.split(","):
        item = part.strip()
        if not item:
            raise UsageError(f"--alphas {text!r}: empty entry (give comma-separated numbers, e.g. 0.025,0.05,0.1)")
        try:
            value = float(item)
        except ValueError:
            raise UsageError(f"--alphas {text!r}: {item!r} is not a number") from None
        if not math.isfinite(value) or value <= 0.0:
            raise UsageError(f"--alphas {text!r}: every alpha must be a finite number > 0, got {item}")
        values.append(value)
    return sorted(set(values))


def geometric_alphas(alpha_min: float, alpha_max: float, steps: int) -> list[float]:
    """`steps` alphas spaced evenly on a log scale from alpha_min to alpha_max, both included, each rounded to
    STEP_DIGITS significant digits (the ends stay exact when they have no more digits than that)."""
    if steps < 2:
        raise UsageError(f"--steps must be >= 2 (alpha_min and alpha_max at least), got {steps}")
    ratio = alpha_max / alpha_min
    raw = [alpha_min * ratio ** (i / (steps - 1)) for i in range(steps)]
    raw[0], raw[-1] = alpha_min, alpha_max
    values = sorted({float(f"{a:.{STEP_DIGITS}g}") for a in raw})
    if len(values) < steps:
        raise UsageError(f"--steps {steps}: alpha_min {alpha_min:g} and alpha_max {alpha_max:g} are too close "
                         f"for {steps} distinct alphas at {STEP_DIGITS} significant digits")
    return values


def alpha_labels(controller: str, alphas: list[float]) -> dict[float, str]:
    """A progress label per alpha, e.g. "MPC alpha=0.1", with as many digits as it takes to tell them apart."""
    for digits in (6, 17):
        labels = {a: f"{controller.upper()} alpha={a:.{digits}g}" for a in alphas}
        if len(set(labels.values())) == len(alphas):
            return labels
    raise AssertionError("distinct floats always get distinct 17-digit labels")


def sweep_note(controller: str, alphas: list[float]) -> dict[str, object]:
    """What marks an eval run as part of a sweep (in its notes, beside the signature; its alpha is the run's
    alpha column): the report reads it."""
    return {"controller": controller, "alphas": list(alphas)}


@dataclass
class _AlphaPlan:
    """One alpha's eval run: its jobs and signature, and (when resuming) the run and what it has finished."""

    alpha: float
    label: str
    jobs: list
    signature: dict[str, object]
    run_id: int | None
    done: set
    before: tuple[int, int]  # (successes, episodes) already recorded


def _plan_alpha(engine, evaluate, controller: str, alpha: float, label: str, world_list, trials: int,  # noqa: ANN001
                seed: int, resume: bool) -> _AlphaPlan:
    """Jobs and signature of one alpha; with `resume`, the newest eval run of the same sweep signature."""
    from cbfsac_cli.store import episodes as episode_store

    row = evaluate.EvalRow(controller, CbfMode.const.value, robot=ROBOT, alpha=alpha)
    jobs = evaluate.plan_jobs([row], world_list, trials, seed)
    # "sweep" in the signature: a sweep resumes only a sweep's run of this alpha (whose notes carry the mark).
    sig = {**evaluate.signature([row], world_list, trials, seed), "sweep": True}
    run_id = evaluate.find_resumable(engine, sig) if resume else None
    done: set = set()
    before = (0, 0)
    if run_id is not None:
        done = episode_store.finished_keys(engine, run_id)
        frame = episode_store.episodes_frame(engine, [run_id])
        before = (int((frame["outcome"] == Outcome.success).sum()), len(frame))
    return _AlphaPlan(alpha, label, jobs, sig, run_id, done, before)


def sweep_command(
    ctx: typer.Context,
    controller: str = typer.Option(ControllerName.mpc.value, "--controller", metavar="mpc|pd",
                                   help="Low-level controller with a ZCBF (dwa has none)."),
    alphas: str | None = typer.Option(None, "--alphas", metavar="A,B,...",
                                      help="Comma-separated alphas [1/s], e.g. 0.025,0.05,0.1."),
    steps: int | None = typer.Option(None, "--steps", metavar="N",
                                     help="N alphas spaced evenly on a log scale from zcbf.<controller>.alpha_min "
                                     "to alpha_max of the resolved config, both included (rounded to 4 "
                                     "significant digits)."),
    worlds: str = typer.Option("test", "--worlds", metavar="SPEC", help="World spec: test, own:0-49, barn:all ..."),
    trials: int = typer.Option(1, "--trials", min=1, help="Episodes per world and alpha."),
    workers: int | None = workers_option(),
    executor: ExecutorName = executor_option(),
    ray_address: str | None = ray_address_option(),
    seed: int = typer.Option(0, "--seed", help="Base seed; each (world, trial) derives its own, the same for "
                             "every alpha."),
    resume: bool = typer.Option(False, "--resume", help="Continue the newest eval run of each alpha of an "
                                "identical sweep, skipping the episodes it already recorded."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object instead of the table."),
) -> None:
    """Sweep the constant alpha of the ZCBF: one eval run per alpha, all on the same worlds and seeds.

    A sweep measures the trade-off that motivates adapting alpha: a small alpha makes the filter brake early
    and far from obstacles (few collisions, but the robot stops short of narrow gaps and times out: deadlock),
    a large alpha lets it come close before it acts (fast, but more collisions). The table gives, per alpha,
    success, collision and timeout rates (95% Wilson interval on success), the mean time to goal of the
    successes and the infeasible control cycles per episode; `cbfsac report` draws the rates against alpha
    beside the SAC (and schedule) rows of the same controller.

    Give the alphas (--alphas) or how many to span between the config's bounds (--steps). Each alpha is its
    own eval run (`cbfsac eval --cbf const --alpha A` on the same jobs), marked as part of the sweep. Ctrl-C
    keeps every finished episode; the same command with --resume runs only the missing ones.

    \b
    Examples:
      cbfsac sweep --controller mpc --steps 5 --worlds test --trials 5 --workers 2
      cbfsac sweep --controller pd --alphas 1.5,2,4,8 --worlds own:0-9
      cbfsac report --out report/        # the "alpha sweep" figure and alpha_sweep.csv
    """
    state: AppState = ctx.obj
    if not has_zcbf(controller):  # a ZCBF, hence an alpha to sweep
        reason = "has no ZCBF, so no alpha to sweep" if controller in CONTROLLERS else "is not a controller"
        raise UsageError(f"--controller {controller} {reason}: use {' or '.join(ZCBF_CONTROLLERS)}")
    if (alphas is None) == (steps is None):
        raise UsageError("give exactly one of --alphas A,B,... (the alphas) or --steps N (N alphas from "
                         "alpha_min to alpha_max on a log scale)")
    spec = executor_spec(executor, workers, ray_address)
    from cbfsac_cli.runtime import worlds as world_runtime

    cfg = state.with_robot(ROBOT)
    if alphas is not None:
        values = parse_alphas(alphas)
    else:
        from cbfsac_cli.runtime import params

        values = geometric_alphas(*params.alpha_range(cfg, controller), int(steps))  # type: ignore[arg-type]
    engine = state.store(create=True)
    world_list = world_runtime.resolve(worlds, lambda: engine)
    run_sweep(state, engine, controller, values, world_list, trials, seed, spec, resume, as_json,
              cfg.to_json())


def run_sweep(state: AppState, engine, controller: str, alphas: list[float], world_list, trials: int,  # noqa: ANN001
              seed: int, spec, resume: bool, as_json: bool, config_json: str) -> None:  # noqa: ANN001
    """Run every alpha's eval run in turn under one progress display (a bar per alpha), on one executor (the
    one `spec` names, kept for the whole sweep), then summarise."""
    from cbfsac_cli.runtime.execution.executor import open_executor

    with open_executor(spec, state.worker_setup([ROBOT]), engine, state.db_url) as executor:
        _run_alphas(engine, controller, alphas, world_list, trials, seed, executor, resume, as_json, config_json)


def _run_alphas(engine, controller: str, alphas: list[float], world_list, trials: int,  # noqa: ANN001
                seed: int, executor, resume: bool, as_json: bool, config_json: str) -> None:  # noqa: ANN001
    from cbfsac_cli.cli.progress import EpisodeProgress
    from cbfsac_cli.report import tables
    from cbfsac_cli.runtime.execution import evaluate
    from cbfsac_cli.store import episodes as episode_store

    console = Console(stderr=as_json)
    labels = alpha_labels(controller, alphas)
    plans = [_plan_alpha(engine, evaluate, controller, a, labels[a], world_list, trials, seed, resume)
             for a in alphas]
    note = sweep_note(controller, alphas)
    resumed = [p for p in plans if p.run_id is not None]
    if resumed:
        console.print("resuming eval runs " + ", ".join(f"{p.run_id} ({p.label}: {p.before[1]} of {len(p.jobs)})"
                                                        for p in resumed))
    run_ids: dict[float, int] = {}
    with EpisodeProgress(console, {p.label: len(p.jobs) for p in plans}, {p.label: p.before for p in plans}) as bars:
        # The alphas run one after another: each bar's clock (elapsed, eta) starts with its own alpha.
        for plan in plans:
            bars.progress.reset(bars.tasks[plan.label], start=False, completed=plan.before[1])
        for plan in plans:
            bars.progress.start_task(bars.tasks[plan.label])
            eval_plan = evaluate.open_eval_run(engine, plan.jobs, plan.signature, command_line(), config_json,
                                               resume=plan.run_id is not None, notes={"sweep": note})
            run_ids[plan.alpha] = eval_plan.run_id
            try:
                evaluate.execute(engine, eval_plan, executor,
                                 lambda job, meta, label=plan.label: bars.advance(label,
                                                                                  meta["outcome"] == Outcome.success))
            except KeyboardInterrupt:
                bars.progress.stop()
                console.print(f"interrupted at {plan.label}: finished episodes are kept (eval runs "
                              f"{', '.join(map(str, run_ids.values()))}); rerun the same command with --resume "
                              "to finish the sweep")
                raise typer.Exit(130) from None
    summary = [{"alpha": a, "eval_run_id": run_ids[a],
                **tables.outcome_rates(episode_store.episodes_frame(engine, [run_ids[a]]))} for a in alphas]
    print_summary(console, controller, summary, as_json)


def _number(value: object) -> float | None:
    """A JSON number, None for NaN (no episodes, no success)."""
    return None if value is None or (isinstance(value, float) and math.isnan(value)) else value  # type: ignore[return-value]


def print_summary(console: Console, controller: str, summary: list[dict[str, object]], as_json: bool) -> None:
    """One rich table (a row per alpha) or one JSON object."""
    from cbfsac_cli.report.intervals import FIGURES, json_interval
    from cbfsac_cli.report.render import interval_text, with_interval

    if as_json:
        keys = ("alpha", "eval_run_id", "episodes", "worlds", "success_rate", "collision_rate", "timeout_rate",
                "mean_barn_score", "infeasible_per_episode", "ci_low", "ci_high", "mean_sim_time_success")
        payload = {"controller": controller, "runs": [
            {k: _number(r[k]) for k in keys}
            | {f"{name}_world": json_interval(r[f"{name}_world_low"], r[f"{name}_world_high"]) for name in FIGURES}
            for r in summary]}
        typer.echo(json.dumps(payload))
        return
    # Light borders and short headers, as `cbfsac report` prints Table I: one row per line in 80 columns, and the
    # 95 % interval over worlds below each figure. At 80 columns (a piped run, a log) a two-word header breaks
    # onto a second line; the numbers never wrap.
    table = Table(title=f"{controller.upper()} alpha sweep (constant-alpha ZCBF)", box=box.SIMPLE_HEAD,
                  collapse_padding=True, pad_edge=False, padding=(0, 0),
                  caption="below each figure: its 95 % interval over worlds (world-clustered bootstrap)\n"
                          "Wilson: the success rate's, over episodes; Inf/ep: infeasible cycles / episode")
    for col in ("alpha", "N", "Success", "Wilson", "Coll", "Tout", "BARN", "T succ (s)", "Inf/ep", "Run"):
        table.add_column(col, justify="right", no_wrap=" " not in col, min_width=10 if col.startswith("T ") else 3)

    def cell(r: dict[str, object], name: str, digits: int = 2) -> str:
        return with_interval(_number(r[name]), r[f"{name}_world_low"], r[f"{name}_world_high"], digits)

    for r in summary:
        table.add_row(f"{r['alpha']:g}", str(r["episodes"]), cell(r, "success_rate"),
                      interval_text(r["ci_low"], r["ci_high"]), cell(r, "collision_rate"),
                      cell(r, "timeout_rate"), cell(r, "mean_barn_score", 3), cell(r, "mean_sim_time_success", 1),
                      _fmt(r["infeasible_per_episode"], 1), str(r["eval_run_id"]))
    console.print(table)


def _fmt(value: object, digits: int = 2) -> str:
    number = _number(value)
    return "-" if number is None else f"{number:.{digits}f}"
