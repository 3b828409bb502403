"""Experience-store figures: insert rate, a training round's window and its mini-batches, on SQLite and PostgreSQL.

Fills a store with `--rows` transitions through `record_episode` (one transaction per episode of
`--episode-len` tuples, the collector's pattern), then times `load_recent` of the newest N_d = `--capacity` (a
training round's window) beside the SQLAlchemy Row-object form it replaced, and the learner's draws of
`--batch` tuples from that window in memory (runtime.learning.learner.train_round). SQLite: a temporary file (WAL,
synchronous=NORMAL). PostgreSQL: a throwaway server on 127.0.0.1 (devtools.local_services; its default
durability, fsync and synchronous_commit on), inserts by binary COPY, skipped with the reason where no server
binaries are installed. Prints a few lines, then exactly one JSON line (PostgreSQL's figures prefixed `postgresql_`).

    .venv/bin/python bench/store.py                  # 1,000,000 rows per backend, ~1-2 min on 2 cores
    .venv/bin/python bench/store.py --rows 100000    # quicker
    .venv/bin/python bench/store.py --backends sqlite
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from sqlalchemy import Engine, select

from cbfsac_cli.config import load_config
from cbfsac_cli.rl.sac import Batch
from cbfsac_cli.runtime.learning.learner import window_batch
from cbfsac_cli.store import open_store, record_episode, start_run
from cbfsac_cli.store.replay import _E, _T, _WINDOW_COLUMNS, load_recent


def _episode(rng: np.random.Generator, length: int) -> dict[str, np.ndarray]:
    """Random tuples of one episode; the last one is terminal."""
    done = np.zeros(length, dtype=bool)
    done[-1] = True
    return {
        "s": rng.normal(size=(length, 9)),
        "a": rng.normal(size=length),
        "r": rng.normal(size=length),
        "s_next": rng.normal(size=(length, 9)),
        "done": done,
        "truncated": np.zeros(length, dtype=bool),
    }


def fill(engine: Engine, rows: int, length: int, rng: np.random.Generator) -> tuple[float, float]:
    """Record episodes until `rows` tuples are stored; (wall, CPU) rates [rows/s] of the writes alone."""
    run_id = start_run(engine, "bench", "bench/store.py", {}, "bench")
    meta = {"world_set": "bench", "world_id": 0, "controller": "mpc", "cbf_mode": "sac", "outcome": "success"}
    wall, cpu, written = 0.0, 0.0, 0
    for trial in range(-(-rows // length)):
        data = _episode(rng, min(length, rows - written))
        wall_start, cpu_start = time.perf_counter(), time.process_time()
        record_episode(engine, run_id, meta | {"trial": trial}, data)
        wall += time.perf_counter() - wall_start
        cpu += time.process_time() - cpu_start
        written += len(data["a"])
    return written / wall, written / cpu


def draw_times(
    engine: Engine, batch: int, newest: int, repeats: int, rng: np.random.Generator
) -> np.ndarray:
    """(wall, process CPU) time of each of `repeats` mini-batch draws [ms], after one warm-up draw: `batch`
    distinct tuples of the newest `newest` of the MPC's, drawn the way train_round draws them (the window read
    once and converted by runtime.learning.learner.window_batch, then rows gathered from its tensors).

    CPU time is reported too because the 2-core machines are shared: wall time includes waiting for a core.
    """
    window = load_recent(engine, newest, controller="mpc")
    whole = window_batch(window, load_config(), "mpc")
    n = window.ids.size

    def draw() -> Batch:
        rows = torch.from_numpy(rng.choice(n, size=batch, replace=False))
        return Batch(*(part.index_select(0, rows) for part in whole))

    draw()
    times = np.empty((2, repeats))
    for i in range(repeats):
        wall, cpu = time.perf_counter(), time.process_time()
        draw()
        times[:, i] = (time.perf_counter() - wall) * 1e3, (time.process_time() - cpu) * 1e3
    return times


def load_recent_rows(engine: Engine, newest: int, controller: str) -> np.ndarray:
    """The window the way load_recent read it before issue 13, kept for the comparison: a SQLAlchemy Core query
    whose Row objects go through np.asarray."""
    query = select(_T.c.id, *_WINDOW_COLUMNS).order_by(_T.c.id.desc()).limit(int(newest))
    query = query.join(_E, _E.c.id == _T.c.episode_id).where(_E.c.controller == controller)
    with engine.connect() as conn:
        rows = conn.execute(query).all()
    return np.asarray(rows[::-1], dtype=np.float64)


def window_seconds(engine: Engine, capacity: int, repeats: int = 5) -> dict[str, float]:
    """Median wall and CPU time [s] of `load_recent` of the newest `capacity` tuples of one controller (the one
    query a training round makes; it then draws its mini-batches in memory), and of the Row-object form it
    replaced, interleaved; checks that both read the same values."""
    readers = {"replay_window": lambda: load_recent(engine, capacity, controller="mpc"),
               "replay_window_rows": lambda: load_recent_rows(engine, capacity, "mpc")}
    wall: dict[str, list[float]] = {name: [] for name in readers}
    cpu: dict[str, list[float]] = {name: [] for name in readers}
    for _ in range(repeats):
        for name, read in readers.items():
            w0, c0 = time.perf_counter(), time.process_time()
            read()
            wall[name].append(time.perf_counter() - w0)
            cpu[name].append(time.process_time() - c0)
    window, rows = load_recent(engine, capacity, controller="mpc"), load_recent_rows(engine, capacity, "mpc")
    np.testing.assert_array_equal(window.ids, rows[:, 0])
    np.testing.assert_array_equal(window.s, rows[:, 1:10])
    figures = {}
    for name in readers:
        figures[f"{name}_s"] = round(float(np.median(wall[name])), 3)
        figures[f"{name}_cpu_s"] = round(float(np.median(cpu[name])), 3)
    return figures


def _summary(name: str, times: np.ndarray) -> dict[str, float]:
    """Median and p95 of wall time, median of CPU time [ms]."""
    return {
        f"{name}_ms_median": round(float(np.median(times[0])), 3),
        f"{name}_ms_p95": round(float(np.percentile(times[0], 95)), 3),
        f"{name}_cpu_ms_median": round(float(np.median(times[1])), 3),
    }


def measure(url: str, args: argparse.Namespace) -> dict[str, float]:
    """Fill the store at `url` and time its reads; the figures of one backend."""
    rng = np.random.default_rng(0)
    engine = open_store(url, create=True)
    try:
        rate, cpu_rate = fill(engine, args.rows, args.episode_len, rng)
        window = window_seconds(engine, args.capacity)
        draws = draw_times(engine, args.batch, args.capacity, args.samples, rng)
    finally:
        engine.dispose()
    figures = {"insert_rows_per_s": round(rate), "insert_rows_per_cpu_s": round(cpu_rate)} | window
    return figures | _summary("minibatch", draws)


def report(name: str, figures: dict[str, float], args: argparse.Namespace) -> None:
    print(f"{name}: insert {figures['insert_rows_per_s']:,} rows/s, {figures['insert_rows_per_cpu_s']:,} per CPU s "
          f"of this process ({args.episode_len} per transaction)")
    print(f"{name}: a training round's window of {args.capacity:,} (load_recent): {figures['replay_window_s']} s "
          f"(CPU {figures['replay_window_cpu_s']} s); through SQLAlchemy Row objects as before: "
          f"{figures['replay_window_rows_s']} s (CPU {figures['replay_window_rows_cpu_s']} s)")
    print(f"{name}: a mini-batch of {args.batch} drawn from that window in memory: median "
          f"{figures['minibatch_ms_median']} ms (CPU {figures['minibatch_cpu_ms_median']} ms), "
          f"p95 {figures['minibatch_ms_p95']} ms")


def main() -> None:
    """Run the benchmark and print its figures; the last line is JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", type=int, default=1_000_000, help="transitions to store")
    parser.add_argument("--episode-len", type=int, default=500, help="tuples per episode transaction")
    parser.add_argument("--batch", type=int, default=512, help="mini-batch size B")
    parser.add_argument("--capacity", type=int, default=50_000, help="replay capacity N_d, the window read")
    parser.add_argument("--samples", type=int, default=200, help="timed mini-batch draws")
    parser.add_argument("--backends", default="sqlite,postgresql", help="comma-separated: sqlite, postgresql")
    args = parser.parse_args()
    backends = args.backends.split(",")
    figures: dict[str, object] = {"rows": args.rows, "episode_len": args.episode_len}
    if "sqlite" in backends:
        with tempfile.TemporaryDirectory(prefix="cbfsac-bench-") as tmp:
            sqlite = measure(f"sqlite:///{Path(tmp) / 'bench.db'}", args)
        report("sqlite", sqlite, args)
        figures |= sqlite
    if "postgresql" in backends:
        sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # devtools/ sits beside the package
        from devtools.local_services import postgres, postgres_unavailable

        reason = postgres_unavailable()
        if reason is None:
            with postgres() as server:
                pg = measure(server.url(), args)
            report("postgresql", pg, args)
            figures |= {f"postgresql_{key}": value for key, value in pg.items()}
        else:
            print(f"postgresql: skipped ({reason})")
            figures["postgresql_skipped"] = reason
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
