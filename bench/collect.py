"""Collection throughput and the paper's training protocol on this machine.

Runs a few SAC collection episodes (stochastic fresh policy, no updates) per controller on train worlds,
measures transitions per second, times SAC updates at the configured batch (512), and projects the wall time of
the paper's protocol: 40 train worlds x 5 episodes with 500 updates after each terminal state, sequential (one
process, one torch thread), = 200 x (episode wall) + 100,000 x (update time).

Also times the command itself, `cbfsac collect` of --pool-episodes episodes and of three times as many (no
updates) with --workers 1 and 2, start-up included: one worker pool, forked from a fork server started with the
command, serves the whole command.

Run: .venv/bin/python bench/collect.py [--episodes 3] [--pool-episodes 8]. Ends with one JSON line.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from cbfsac_cli.config import load_config
from cbfsac_cli.rl.sac import Batch
from cbfsac_cli.runtime import learner
from cbfsac_cli.runtime.pool import EpisodeWorker, Job, WorkerSetup, episode_seed
from cbfsac_cli.worldset import load_project_worlds, project_split


def collect_rate(controller: str, episodes: int) -> tuple[float, float]:
    """(transitions per wall second, mean wall seconds per episode) of SAC collection episodes."""
    cfg = load_config()
    agent = learner.new_agent(cfg, controller, seed=0)
    version = 1
    worker = EpisodeWorker(WorkerSetup.of(load_config(), {version: agent.state_dict_bytes()}))
    worlds = {w.world_id: w for w in load_project_worlds()}
    train = [worlds[i] for i in project_split()["train"][:episodes]]
    steps, walls = 0, []
    for w in train:
        start = time.perf_counter()
        result = worker.run(Job(world=w, controller=controller, cbf="sac", trial=0, seed=episode_seed(0, w, 0),
                                policy_version=version, explore=True))
        walls.append(time.perf_counter() - start)
        steps += 0 if result.transitions is None else len(result.transitions["r"])
    return steps / sum(walls), statistics.mean(walls)


def command_seconds(workers: int, episodes: int) -> float:
    """Wall seconds of `cbfsac collect` of `episodes` PD episodes (random actions, no updates) into a new store."""
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "cbfsac_cli", "--db", f"sqlite:///{Path(tmp) / 'bench.db'}",
               "collect", "--controller", "pd", "--worlds", f"own:0-{episodes - 1}", "--episodes-per-world", "1",
               "--updates-per-episode", "0", "--policy", "random", "--workers", str(workers)]
        start = time.perf_counter()
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        return time.perf_counter() - start


def update_ms(repeats: int = 20) -> float:
    cfg = load_config()
    agent = learner.new_agent(cfg, "mpc", seed=0)
    rng = np.random.default_rng(0)
    b = cfg.sac.batch_size
    batch = Batch(s=rng.normal(size=(b, 9)), a=rng.uniform(-1, 1, (b, 1)), r=rng.normal(size=b),
                  s_next=rng.normal(size=(b, 9)), done=np.zeros(b))
    agent.update(batch)
    samples = []
    for _ in range(repeats):
        start = time.perf_counter()
        agent.update(batch)
        samples.append(time.perf_counter() - start)
    return statistics.median(samples) * 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=3)
    ap.add_argument("--pool-episodes", type=int, default=8)
    args = ap.parse_args()
    torch.set_num_threads(1)
    figures: dict[str, float] = {}
    for controller in ("pd", "mpc"):
        rate, wall = collect_rate(controller, args.episodes)
        figures[f"{controller}_transitions_per_s"] = round(rate, 1)
        figures[f"{controller}_episode_wall_s"] = round(wall, 2)
        print(f"{controller}: {rate:.0f} transitions/s collected, {wall:.2f} s per episode")
    for episodes in sorted({args.pool_episodes, 3 * args.pool_episodes}):
        for workers in (1, 2):
            seconds = command_seconds(workers, episodes)
            suffix = "" if episodes == args.pool_episodes else f"_{episodes}ep"
            figures[f"collect_command_s_workers{workers}{suffix}"] = round(seconds, 1)
            print(f"cbfsac collect, {episodes} episodes, --workers {workers}: {seconds:.1f} s")
    ms = update_ms()
    figures["update_ms_batch512"] = round(ms, 2)
    for controller in ("pd", "mpc"):
        hours = (200 * figures[f"{controller}_episode_wall_s"] + 200 * 500 * ms / 1e3) / 3600
        figures[f"{controller}_paper_protocol_h"] = round(hours, 2)
        print(f"{controller}: paper protocol (200 episodes, 500 updates each) ~ {hours:.2f} h sequential")
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
