"""Re-make the headline of docs/results.md: Table I and the two constant-alpha sweeps on the test worlds of each
family, into a fresh store, then the tables written between the headline markers of docs/results.md.

    .venv/bin/python scripts/headline_results.py --db sqlite:////tmp/results.db [--trials 5] [--workers 2]
        [--families static,dynamic] [--resume] [--tables-only] [--out docs/results.md]

`make results` runs it with the defaults. Every episode goes through the `cbfsac` command line (eval and sweep,
the shipped config), so the figures are what a user's commands give. On the project's 2-core machines, with one
worker, a family's Table I at 5 trials took ~2.5 h of one core (the DWA ~80 min of it) and its two sweeps ~2.5 h
more (docs/results.md gives each command's wall time): run it overnight, or with --workers 2, or --trials 3.
--resume continues the jobs of an interrupted run in the same store; --tables-only rewrites the tables from
the store without running anything. Prints one JSON line at the end (the tables' figures).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from cbfsac_cli.report import tables  # noqa: E402
from cbfsac_cli.report.gather import sweep_alphas  # noqa: E402
from cbfsac_cli.store import episodes_frame, list_runs, make_engine  # noqa: E402
from cbfsac_cli.store.schema import open_store  # noqa: E402

RESULTS = ROOT / "docs" / "results.md"
START, END = "<!-- headline:start -->", "<!-- headline:end -->"
ROWS = [("mpc", "none"), ("mpc", "const"), ("mpc", "schedule"), ("pd", "none"), ("pd", "const"), ("pd", "schedule"),
        ("dwa", None)]
SWEEPS = {"mpc": "0.1,0.3,1,2,3", "pd": "0.25,0.5,1,1.5,2.5"}
#: The world_set column of each family's episodes (the static family is the project's own set).
WORLD_SETS = {"static": "own", "dynamic": "dynamic"}


def jobs(family: str, trials: int, workers: int) -> list[list[str]]:
    """The cbfsac commands (after --db) of one family: Table I's rows, then the two sweeps."""
    common = ["--worlds", f"{family}:test", "--trials", str(trials), "--workers", str(workers)]
    out = [["eval", "--controller", c, *(["--cbf", m] if m else []), *common] for c, m in ROWS]
    return out + [["sweep", "--controller", c, "--alphas", alphas, *common] for c, alphas in SWEEPS.items()]


def run(db: str, args: list[str], resume: bool) -> float:
    """One command; with resume, continued where a run exists (a fresh start where none does). Wall time [s]."""
    start = time.monotonic()
    base = [sys.executable, "-m", "cbfsac_cli", "--db", db, *args]
    done = subprocess.run([*base, "--resume"] if resume else base, cwd=ROOT, capture_output=True, text=True)
    if resume and done.returncode == 2 and "no eval run in this store matches" in done.stderr:
        done = subprocess.run(base, cwd=ROOT, capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(args)} failed ({done.returncode}): {done.stderr.strip().splitlines()[-1:]}")
    return time.monotonic() - start


def headline(db: str, families: list[str]) -> tuple[str, dict[str, object]]:
    """The markdown of the headline tables from the store, and their figures for the JSON line."""
    engine = make_engine(db)
    sweep_runs = set(sweep_alphas(list_runs(engine, kind="eval")))
    frame = tables.normalise(episodes_frame(engine))
    lines, figures = [], {}
    for family in families:
        part = frame[frame["world_set"] == WORLD_SETS.get(family, family)]
        rows = tables.table_one(part[~part["run_id"].astype(int).isin(sweep_runs)])
        lines += [f"**Table I, `{family}:test`** (episodes, success with its 95 % interval over worlds, collision, "
                  "BARN score with its interval)", "", "| row | N | success | collision | BARN |",
                  "|---|---|---|---|---|"]
        for r in rows.to_dict("records"):
            success = _with(r, "success_rate", 2)
            lines.append(f"| {r['label']} | {r['episodes']} | {success} | {r['collision_rate']:.3f} | "
                         f"{_with(r, 'mean_barn_score', 3)} |")
            figures[f"{family}/{r['label']}"] = {"success": r["success_rate"], "barn": r["mean_barn_score"]}
        lines.append("")
    return "\n".join(lines), figures


def _with(row: dict[str, object], name: str, digits: int) -> str:
    """"0.913 [0.87, 0.95]": a figure (3 decimals) and its interval over worlds."""
    low, high = row[f"{name}_world_low"], row[f"{name}_world_high"]
    return f"{row[name]:.3f} [{low:.{digits}f}, {high:.{digits}f}]"


def write(markdown: str, stamp: str, out: Path = RESULTS) -> None:
    """Replace what lies between the headline markers of `out` (appended with them when absent)."""
    text = out.read_text(encoding="utf-8") if out.exists() else ""
    block = f"{START}\n{stamp}\n\n{markdown}\n{END}"
    if START in text and END in text:
        text = text[:text.index(START)] + block + text[text.index(END) + len(END):]
    else:
        text = text.rstrip("\n") + "\n\n## Headline (scripts/headline_results.py)\n\n" + block + "\n"
    out.write_text(text, encoding="utf-8")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--db", required=True, help="the store (a fresh one, or the interrupted one with --resume)")
    parser.add_argument("--trials", type=int, default=5)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--families", default="static,dynamic")
    parser.add_argument("--resume", action="store_true")
    parser.add_argument("--tables-only", action="store_true")
    parser.add_argument("--out", type=Path, default=RESULTS, help="the markdown file (default docs/results.md)")
    args = parser.parse_args()
    families = [f.strip() for f in args.families.split(",") if f.strip()]
    walls: dict[str, float] = {}
    if not args.tables_only:
        if not args.resume and list_runs(open_store(args.db, create=True), kind="eval"):
            raise SystemExit(f"{args.db} already holds eval runs: name a fresh store, or pass --resume")
        for family in families:
            for job in jobs(family, args.trials, args.workers):
                key = " ".join(job[:3]) + f" {family}"
                walls[key] = round(run(args.db, job, args.resume), 1)
                print(f"{key}: {walls[key]:.0f} s", flush=True)
    markdown, figures = headline(args.db, families)
    stamp = (f"Made by `scripts/headline_results.py --trials {args.trials} --workers {args.workers}` "
             f"({time.strftime('%Y-%m-%d', time.gmtime())}); wall times per command: {json.dumps(walls)}")
    write(markdown, stamp, args.out)
    print(json.dumps({"families": families, "trials": args.trials, "wall_s": walls, "rows": figures}))


if __name__ == "__main__":
    main()
