"""Experience-store figures: insert rate and mini-batch sampling latency on a temporary SQLite file.

Fills a store with `--rows` transitions through `record_episode` (one transaction per episode of
`--episode-len` tuples, the collector's pattern), then times `sample_batch` of `--batch` tuples from the
newest N_d = `--capacity` and from the whole table. Prints a few lines, then exactly one JSON line.

    .venv/bin/python bench/store.py                 # 1,000,000 rows, ~20-40 s on 2 cores
    .venv/bin/python bench/store.py --rows 100000   # quicker
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
from sqlalchemy import Engine

from cbfsac_cli.store import open_store, record_episode, sample_batch, start_run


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


def sample_times(
    engine: Engine, batch: int, newest: int, repeats: int, rng: np.random.Generator
) -> np.ndarray:
    """(wall, process CPU) time of each of `repeats` sample_batch calls [ms], after one warm-up call.

    CPU time is reported too because the 2-core machines are shared: wall time includes waiting for a core.
    """
    sample_batch(engine, batch, newest, rng)
    times = np.empty((2, repeats))
    for i in range(repeats):
        wall, cpu = time.perf_counter(), time.process_time()
        sample_batch(engine, batch, newest, rng)
        times[:, i] = (time.perf_counter() - wall) * 1e3, (time.process_time() - cpu) * 1e3
    return times


def _summary(name: str, times: np.ndarray) -> dict[str, float]:
    """Median and p95 of wall time, median of CPU time [ms]."""
    return {
        f"{name}_ms_median": round(float(np.median(times[0])), 3),
        f"{name}_ms_p95": round(float(np.percentile(times[0], 95)), 3),
        f"{name}_cpu_ms_median": round(float(np.median(times[1])), 3),
    }


def main() -> None:
    """Run the benchmark and print its figures; the last line is JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", type=int, default=1_000_000, help="transitions to store")
    parser.add_argument("--episode-len", type=int, default=500, help="tuples per episode transaction")
    parser.add_argument("--batch", type=int, default=512, help="mini-batch size B")
    parser.add_argument("--capacity", type=int, default=50_000, help="replay capacity N_d sampled from")
    parser.add_argument("--samples", type=int, default=200, help="timed sample_batch calls")
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    with tempfile.TemporaryDirectory(prefix="cbfsac-bench-") as tmp:
        engine = open_store(f"sqlite:///{Path(tmp) / 'bench.db'}", create=True)
        rate, cpu_rate = fill(engine, args.rows, args.episode_len, rng)
        newest = sample_times(engine, args.batch, args.capacity, args.samples, rng)
        whole = sample_times(engine, args.batch, args.rows, args.samples, rng)
        engine.dispose()
    figures = {"rows": args.rows, "episode_len": args.episode_len, "insert_rows_per_s": round(rate)}
    figures["insert_rows_per_cpu_s"] = round(cpu_rate)
    figures |= _summary("sample_512", newest) | _summary("sample_512_all_rows", whole)
    print(f"insert: {figures['insert_rows_per_s']:,} rows/s", end="")
    print(f", {figures['insert_rows_per_cpu_s']:,} per CPU s ({args.episode_len} per transaction)")
    print(f"sample {args.batch} of newest {args.capacity:,}: ", end="")
    print(f"median {figures['sample_512_ms_median']} ms", end="")
    print(f" (CPU {figures['sample_512_cpu_ms_median']} ms), p95 {figures['sample_512_ms_p95']} ms")
    print(f"sample {args.batch} of all {args.rows:,}: median {figures['sample_512_all_rows_ms_median']} ms")
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
