"""Generate the project's own BARN-style world set into worlds/ (worlds.npz + manifest.json).

    .venv/bin/python scripts/generate_worlds.py [--seed 7] [--out worlds]

300 worlds (25 per (fill p, smoothing s) pair), their C-spaces, A* paths and BARN metrics, plus a fixed
train/val/test split (40/50/50 worlds, stratified by difficulty; val drawn after train/test from the rest, so
train and test are those of the set before val existed). Deterministic for a seed.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from cbfsac_cli.geometry.barn import challenge_path_m, optimal_time, path_length  # noqa: E402
from cbfsac_cli.geometry.generator import (  # noqa: E402
    GENERATOR_VERSION,
    N_WORLDS,
    SPLIT_RULE,
    WORLDS_PER_PAIR,
    GeneratedWorld,
    difficulty_scores,
    generate_world,
    project_splits,
)
from cbfsac_cli.geometry.world import METRIC_NAMES  # noqa: E402

DEFAULT_SEED = 7


def world_arrays(worlds: list[GeneratedWorld]) -> dict[str, np.ndarray]:
    """The set as compact arrays; paths padded with -1 to the longest, with their lengths."""
    longest = max(len(w.path) for w in worlds)
    paths = np.full((len(worlds), longest, 2), -1, dtype=np.int16)
    for k, w in enumerate(worlds):
        paths[k, : len(w.path)] = w.path
    return {
        "world_ids": np.array([w.world_id for w in worlds], dtype=np.int16),
        "grids": np.stack([w.grid for w in worlds]).astype(np.uint8),
        "cspaces": np.stack([w.cspace for w in worlds]).astype(np.uint8),
        "paths": paths,
        "path_lengths": np.array([len(w.path) for w in worlds], dtype=np.int16),
        "metrics": np.stack([w.metrics for w in worlds]),
        "fill": np.array([w.fill for w in worlds]),
        "smoothing": np.array([w.smoothing for w in worlds], dtype=np.int8),
    }


def manifest(worlds: list[GeneratedWorld], seed: int, split: dict[str, list[int]], difficulty: np.ndarray) -> dict:
    """The manifest.json content."""
    split_of = {i: name for name, ids in split.items() for i in ids}
    entries = []
    for w, score in zip(worlds, difficulty, strict=True):
        route = challenge_path_m(w.path)
        entries.append(
            {
                "id": w.world_id,
                "fill": w.fill,
                "smoothing": w.smoothing,
                "split": split_of.get(w.world_id),
                "difficulty": round(float(score), 4),
                "path_cells": len(w.path),
                "path_length_m": round(path_length(route), 4),
                "optimal_time_s": round(optimal_time(route), 4),
                "metrics": {name: round(float(v), 6) for name, v in zip(METRIC_NAMES, w.metrics, strict=True)},
            }
        )
    return {
        "set_name": "own",
        "generator": "BARN cellular automaton (cbfsac_cli.geometry.generator)",
        "generator_version": GENERATOR_VERSION,
        "seed": seed,
        "n_worlds": len(worlds),
        "metric_names": list(METRIC_NAMES),
        "split_rule": SPLIT_RULE,
        "split": split,
        "worlds": entries,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=DEFAULT_SEED, help="set seed (default %(default)s)")
    parser.add_argument("--out", type=Path, default=REPO / "worlds", help="output directory (default worlds/)")
    args = parser.parse_args(argv)

    started = time.perf_counter()
    worlds = [generate_world(args.seed, k) for k in range(N_WORLDS)]
    elapsed = time.perf_counter() - started
    metrics = np.stack([w.metrics for w in worlds])
    difficulty = difficulty_scores(metrics)
    pair_index = np.array([k // WORLDS_PER_PAIR for k in range(N_WORLDS)])
    split = project_splits(args.seed, difficulty, pair_index)

    args.out.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(args.out / "worlds.npz", **world_arrays(worlds))
    text = json.dumps(manifest(worlds, args.seed, split, difficulty), indent=1)
    (args.out / "manifest.json").write_text(text + "\n", encoding="utf-8")
    (args.out / "__init__.py").touch()
    attempts = [w.attempts for w in worlds]
    print(
        f"{len(worlds)} worlds in {elapsed:.1f} s (maps drawn per world: mean {np.mean(attempts):.0f}, "
        f"max {max(attempts)}) -> {args.out}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
