"""SAC cost on this CPU: the package's update side by side with the plain reference update (bench/sac_reference.py,
the pre-issue-13 form), ms per update at batch 512 and 256 with the shipped 2x256 networks, at 1 and 2 torch
threads; the floor of the 16 matrix products an update cannot avoid; and the actor's cost for one state
(agent.act and the exported torch.export module) in microseconds.

Run: .venv/bin/python bench/sac.py [--repeats 60]. Prints a table, then exactly one JSON line.

Both agents start from the same seed (hence the same weights) and train on the same batch; their updates are
interleaved one by one, so a change in the machine's load hits both alike. Figures are medians of the process
CPU time (all threads) and of wall time per update. The 2-core machines are shared: compare the two columns
of one run, not runs on different days. With 2 threads, wall time is what the learner waits, CPU time what it
takes from a collector on the other core; on a loaded machine OpenMP's default spin-waiting can make 2 threads
tens of times slower than 1 (OMP_WAIT_POLICY=PASSIVE in the environment avoids that collapse).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections.abc import Callable

import numpy as np
import torch
from sac_reference import ReferenceSAC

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


def as_float32(batch: Batch) -> Batch:
    """The batch as the learner hands it over: float32 tensors gathered from the round's window."""
    return Batch(*(torch.as_tensor(np.asarray(x), dtype=torch.float32) for x in batch))


def side_by_side(batch_size: int, threads: int, repeats: int, warmup: int = 5) -> dict[str, float]:
    """Median CPU and wall ms per update of the package's agent and of the reference, interleaved."""
    torch.set_num_threads(threads)
    new = SACAgent(9, 1, PARAMS, 0, normalisation=NORM, alpha_bounds=BOUNDS)
    ref = ReferenceSAC(9, 1, PARAMS, 0, NORM)
    batch = random_batch(np.random.default_rng(0), batch_size)
    tensors = as_float32(batch)
    agents: dict[str, Callable[[], object]] = {"new": lambda: new.update(tensors), "ref": lambda: ref.update(batch)}
    cpu: dict[str, list[float]] = {name: [] for name in agents}
    wall: dict[str, list[float]] = {name: [] for name in agents}
    for k in range(warmup + repeats):
        for name, step in agents.items():
            c0, w0 = time.process_time(), time.perf_counter()
            step()
            if k >= warmup:
                cpu[name].append(time.process_time() - c0)
                wall[name].append(time.perf_counter() - w0)
    out: dict[str, float] = {}
    for name in agents:
        out[f"{name}_cpu_ms"] = 1e3 * statistics.median(cpu[name])
        out[f"{name}_wall_ms"] = 1e3 * statistics.median(wall[name])
    return out


def gemm_floor_ms(batch_size: int, threads: int, repeats: int) -> float:
    """CPU ms of the 16 (batch x 256) x (256 x 256) products one update needs whatever its form: 8 forward (actor
    at s' and s, two target critics, two critics at (s, a) and at (s, a~)), 5 input gradients (two critics in
    the critic loss, two in the actor step, the actor), 3 weight gradients (two critics, the actor)."""
    torch.set_num_threads(threads)
    x, g, w = torch.randn(batch_size, 256), torch.randn(batch_size, 256), torch.randn(256, 256)

    def products() -> None:
        for _ in range(8):
            torch.mm(x, w)
        for _ in range(5):
            torch.mm(g, w.t())
        for _ in range(3):
            torch.mm(x.t(), g)

    for _ in range(3):
        products()
    samples = []
    for _ in range(repeats):
        start = time.process_time()
        products()
        samples.append(time.process_time() - start)
    return 1e3 * statistics.median(samples)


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
    parser.add_argument("--repeats", type=int, default=60, help="timed updates per setting and agent")
    args = parser.parse_args()
    results: dict[str, float] = {}
    print(f"{'setting':12s} {'new CPU':>9s} {'ref CPU':>9s} {'new wall':>9s} {'ref wall':>9s} {'ref/new':>8s}"
          f" {'GEMM floor':>11s}  [ms per update]")
    for threads in (1, 2):
        for batch_size in (512, 256):
            tag = f"b{batch_size}_t{threads}"
            figures = side_by_side(batch_size, threads, args.repeats)
            floor = gemm_floor_ms(batch_size, threads, args.repeats)
            results |= {f"update_ms_{tag}": figures["new_cpu_ms"], f"ref_update_ms_{tag}": figures["ref_cpu_ms"],
                        f"update_wall_ms_{tag}": figures["new_wall_ms"],
                        f"ref_update_wall_ms_{tag}": figures["ref_wall_ms"],
                        f"speedup_cpu_{tag}": figures["ref_cpu_ms"] / figures["new_cpu_ms"],
                        f"gemm_floor_ms_{tag}": floor}
            print(f"{tag:12s} {figures['new_cpu_ms']:9.2f} {figures['ref_cpu_ms']:9.2f} "
                  f"{figures['new_wall_ms']:9.2f} {figures['ref_wall_ms']:9.2f} "
                  f"{figures['ref_cpu_ms'] / figures['new_cpu_ms']:8.2f} {floor:11.2f}")
    for key, value in forward_us(repeats=50 * args.repeats).items():
        results[key] = value
        print(f"{key:28s} {value:8.1f} us")
    blob = SACAgent(9, 1, PARAMS, 0, normalisation=NORM, alpha_bounds=BOUNDS).state_dict_bytes()
    results["checkpoint_bytes"] = float(len(blob))
    rounded = {k: round(v, 3) for k, v in results.items()}
    print(json.dumps({"bench": "sac", "torch": torch.__version__, "repeats": args.repeats, **rounded}))


if __name__ == "__main__":
    main()
