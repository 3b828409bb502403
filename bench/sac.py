"""SAC cost on this CPU: ms per update (batch 512 and 256, 2x256 networks) at 1 and 2 torch threads, and the
actor's cost for one state (agent.act and the exported torch.export module) in microseconds.

Run: .venv/bin/python bench/sac.py [--repeats 30]. Prints a table, then exactly one JSON line.
Figures are medians; on a shared machine they are noisy (rerun and compare).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections.abc import Callable

import numpy as np
import torch

from cbfsac_cli.config import load_config
from cbfsac_cli.rl.sac import Batch, SACAgent
from cbfsac_cli.rl.serialize import export_actor, load_actor
from cbfsac_cli.runtime import params

# The shipped defaults (configs/default.toml): 2x256, lr 3e-4, MPC alpha bounds.
_CFG = load_config()
PARAMS = params.sac_params(_CFG)
NORM = params.state_normalisation(_CFG, "mpc")
BOUNDS = params.alpha_bounds(_CFG, "mpc")


def median_seconds(fn: Callable[[], object], repeats: int, warmup: int) -> float:
    for _ in range(warmup):
        fn()
    samples = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - start)
    return statistics.median(samples)


def random_batch(rng: np.random.Generator, n: int) -> Batch:
    return Batch(s=rng.normal(size=(n, 9)), a=rng.uniform(-1, 1, (n, 1)), r=rng.normal(size=n),
                 s_next=rng.normal(size=(n, 9)), done=np.zeros(n))


def update_ms(batch_size: int, threads: int, repeats: int) -> float:
    torch.set_num_threads(threads)
    agent = SACAgent(9, 1, PARAMS, 0, normalisation=NORM, alpha_bounds=BOUNDS)
    batch = random_batch(np.random.default_rng(0), batch_size)
    return 1e3 * median_seconds(lambda: agent.update(batch), repeats, warmup=5)


def forward_us(repeats: int) -> dict[str, float]:
    torch.set_num_threads(1)
    agent = SACAgent(9, 1, PARAMS, 0, normalisation=NORM, alpha_bounds=BOUNDS)
    state = np.random.default_rng(1).normal(size=9)
    module, _ = load_actor(export_actor(agent))
    x = torch.as_tensor(state[None, :], dtype=torch.float32)  # the exported actor takes (B, 9)

    def exported() -> torch.Tensor:
        with torch.no_grad():
            return module(x)

    return {
        "act_deterministic_us": 1e6 * median_seconds(lambda: agent.act(state, True), repeats, warmup=50),
        "act_stochastic_us": 1e6 * median_seconds(lambda: agent.act(state, False), repeats, warmup=50),
        "exported_us": 1e6 * median_seconds(exported, repeats, warmup=50),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=30, help="timed updates per setting")
    args = parser.parse_args()
    results: dict[str, float] = {}
    for threads in (1, 2):
        for batch_size in (512, 256):
            key = f"update_ms_b{batch_size}_t{threads}"
            results[key] = update_ms(batch_size, threads, args.repeats)
            print(f"{key:28s} {results[key]:8.2f} ms")
    for key, value in forward_us(repeats=50 * args.repeats).items():
        results[key] = value
        print(f"{key:28s} {value:8.1f} us")
    blob = SACAgent(9, 1, PARAMS, 0, normalisation=NORM, alpha_bounds=BOUNDS).state_dict_bytes()
    results["checkpoint_bytes"] = float(len(blob))
    rounded = {k: round(v, 3) for k, v in results.items()}
    print(json.dumps({"bench": "sac", "torch": torch.__version__, **rounded}))


if __name__ == "__main__":
    main()
