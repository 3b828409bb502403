"""`cbfsac policy list` and `cbfsac policy export`: the stored SAC policy versions."""

from __future__ import annotations

import json
from pathlib import Path

import typer
from rich.console import Console
from rich.table import Table

from cbfsac_cli.cli.outputs import output_file, write_with
from cbfsac_cli.errors import UsageError

# The store (SQLAlchemy), the worlds (scipy), torch and the episode machinery are imported inside the commands:
# `cbfsac --help` stays fast.


app = typer.Typer(help="Inspect and export SAC policy versions.", no_args_is_help=True)


@app.command("list")
def policy_list(ctx: typer.Context,
                as_json: bool = typer.Option(False, "--json", help="One JSON object per version.")) -> None:
    """Every stored policy version with its lineage and training metrics."""
    from cbfsac_cli.store import policies, runs

    engine = ctx.obj.store()
    runs.reap_crashed(engine)  # a version's run shows as crashed when its process died
    status = {r.id: runs.shown_status(r) for r in runs.list_runs(engine)}  # "probably crashed" read-only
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


@app.command("export")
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

    engine = ctx.obj.store()
    number, agent, meta = load_agent(engine, version)  # a store or version problem is named first
    if out.suffix != ".pt2":  # torch.export.load warns on any other name (and means to refuse it)
        raise UsageError(f"--out {out}: the exported actor is a torch.export archive, name it FILE.pt2")
    output_file(out, "--out")
    blob = export_actor(agent)
    write_with("--out", out, lambda: out.write_bytes(blob))
    Console().print(f"wrote policy v{number} ({meta.controller}) to {out}: input s = [theta, v, a, omega, d_o, "
                    "gamma_d, rho, alpha, h] (raw units, shape (B, 9)), output alpha_dot (B, 1) (deterministic)",
                    markup=False)
