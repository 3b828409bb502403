"""Collection throughput and the paper's training protocol on this machine.

Runs a few SAC collection episodes (stochastic fresh policy, no updates) per controller on train worlds,
measures transitions per second, times SAC updates at the configured batch (512), and projects the wall time of
the paper's protocol: 40 train worlds x 5 episodes with 500 updates after each terminal state, sequential (one
process, one torch thread), = 200 x (episode wall) + 100,000 x (update time).

Also times the command itself, `cbfsac collect` of --pool-episodes episodes and of three times as many (no
updates) with --workers 1 and 2, start-up included: one worker pool, forked from a fork server started with the
command, serves the whole command.

And both training protocols of `cbfsac collect` side by side, the real command with the configured networks,
batch and K (default MPC, 4 train worlds x 2 episodes x 500 updates): `--protocol sync` (K updates after each
terminal state, in the command's process) and `--protocol async` (a learner process beside the collector, K
updates owed per finished episode, the debt paid when collection ends), each on a copy of one store that already
holds --warmup-worlds x 2 random episodes (more than a batch: both then run exactly episodes x K updates, where
a fresh store makes sync skip the rounds before its first batch). From each run's store it reads the run's
wall time, the episodes' summed wall time and the learner's update rate, and extrapolates the paper's protocol
(40 x 5 episodes x 500 updates): sync as the run's wall per episode x 200, async as the slower of the two
streams (200 episodes of collection, 100,000 updates at the run's update rate) plus one episode's updates. An
extrapolation: the small protocol's worlds and policies are not the full one's.

Run: .venv/bin/python bench/collect.py [--episodes 3] [--pool-episodes 8] [--protocol-worlds 4]
[--protocol-episodes 2] [--only protocols] [--set KEY=VALUE ...]. Ends with one JSON line.
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from sqlalchemy import select

from cbfsac_cli.config import load_config
from cbfsac_cli.rl.sac import Batch
from cbfsac_cli.runtime.execution.pool import EpisodeWorker, Job, WorkerSetup, episode_seed
from cbfsac_cli.runtime.learning import learner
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


def warm_store(path: Path, controller: str, worlds: list[int], overrides: list[str]) -> None:
    """A store holding more than one batch of tuples: random-action episodes on `worlds`, no updates (the
    paper's first episodes; a run that starts below a batch skips its first rounds under --protocol sync)."""
    sets = [arg for value in overrides for arg in ("--set", value)]
    subprocess.run([sys.executable, "-m", "cbfsac_cli", "--db", f"sqlite:///{path}", *sets, "collect",
                    "--controller", controller, "--worlds", "own:" + ",".join(map(str, worlds)),
                    "--episodes-per-world", "2", "--updates-per-episode", "0", "--policy", "random"],
                   check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def protocol_run(protocol: str, controller: str, worlds: int, episodes: int, updates: int,
                 overrides: list[str], warm: Path) -> dict[str, float]:
    """One `cbfsac collect --protocol PROTOCOL` on a copy of the warm store (fresh policy, K = updates) and what
    the store says of it: command and run wall [s], summed episode wall [s], updates run, the updates' rate [1/s]
    between the first and the last version published (async: the learner's own pace, its idle waits included),
    the final policy's n_updates."""
    from cbfsac_cli.runtime.learning.learner import load_agent
    from cbfsac_cli.store import find_run, list_policies, make_engine
    from cbfsac_cli.store.models import Episode

    ids = ",".join(str(i) for i in project_split()["train"][:worlds])
    with tempfile.TemporaryDirectory() as tmp:
        url = f"sqlite:///{Path(tmp) / 'protocol.db'}"
        shutil.copyfile(warm, Path(tmp) / "protocol.db")
        sets = [arg for value in overrides for arg in ("--set", value)]
        cmd = [sys.executable, "-m", "cbfsac_cli", "--db", url, *sets, "collect", "--controller", controller,
               "--worlds", f"own:{ids}", "--episodes-per-world", str(episodes), "--updates-per-episode", str(updates),
               "--policy", "random", "--protocol", protocol]
        start = time.perf_counter()
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        command = time.perf_counter() - start
        engine = make_engine(url)
        run = find_run(engine, kind="collect", status="done")
        assert run is not None and run.ended_at is not None
        with engine.connect() as conn:
            walls = [w for (w,) in conn.execute(select(Episode.wall_time).where(Episode.run_id == run.id))]
        metas = list_policies(engine)  # none when the store never held a batch of tuples
        done = sum(int((m.metrics or {}).get("updates", 0)) for m in metas)
        span = (metas[-1].created_at - metas[0].created_at).total_seconds() if metas else 0.0
        paced = done - int((metas[0].metrics or {}).get("updates", 0)) if metas else 0  # after the first version
        n_updates = load_agent(engine, "latest")[1].n_updates if metas else 0
    return {"command_s": command, "run_s": (run.ended_at - run.started_at).total_seconds(),
            "episodes": len(walls), "episode_wall_sum_s": float(sum(walls)), "updates": done,
            "updates_per_s": paced / span if span > 0 else float("nan"), "n_updates": n_updates}


def protocols(args: argparse.Namespace, figures: dict[str, float]) -> None:
    """Both protocols on the small protocol, and the full protocol's wall extrapolated from each."""
    full_episodes, k = 200, args.protocol_updates
    with tempfile.TemporaryDirectory() as tmp:
        warm = Path(tmp) / "warm.db"
        warm_store(warm, args.controller, project_split()["train"][-args.warmup_worlds:], args.set or [])
        results = {p: protocol_run(p, args.controller, args.protocol_worlds, args.protocol_episodes, k, args.set or [],
                                   warm) for p in ("sync", "async")}
    for protocol, r in results.items():
        n = r["episodes"]
        if protocol == "sync":  # its updates run between the episodes, in the command's process
            r["updates_per_s"] = r["updates"] / max(r["run_s"] - r["episode_wall_sum_s"], 1e-9)
            full = r["run_s"] / n * full_episodes
        else:  # the slower stream, then the last episode's K updates
            collection = r["episode_wall_sum_s"] / n * full_episodes
            learning = full_episodes * k / r["updates_per_s"]
            full = max(collection, learning) + k / r["updates_per_s"]
        key = f"{protocol}_{args.controller}_{args.protocol_worlds}x{args.protocol_episodes}x{k}"
        figures[f"{key}_command_s"] = round(r["command_s"], 1)
        figures[f"{key}_run_s"] = round(r["run_s"], 1)
        figures[f"{key}_episode_wall_sum_s"] = round(r["episode_wall_sum_s"], 1)
        figures[f"{key}_updates_per_s"] = round(r["updates_per_s"], 1)
        figures[f"{key}_final_n_updates"] = r["n_updates"]
        figures[f"{protocol}_{args.controller}_full_protocol_extrapolated_min"] = round(full / 60, 1)
        print(f"collect --protocol {protocol}, {args.controller}, {args.protocol_worlds} worlds x "
              f"{args.protocol_episodes} episodes x {k} updates: command {r['command_s']:.1f} s, run "
              f"{r['run_s']:.1f} s (episodes {r['episode_wall_sum_s']:.1f} s, {r['updates_per_s']:.1f} updates/s, "
              f"final policy {r['n_updates']} updates); 40 x 5 x {k} extrapolated: {full / 60:.1f} min")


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
    ap.add_argument("--controller", default="mpc", choices=("mpc", "pd"), help="of the protocol runs")
    ap.add_argument("--protocol-worlds", type=int, default=4)
    ap.add_argument("--protocol-episodes", type=int, default=2)
    ap.add_argument("--protocol-updates", type=int, default=500)
    ap.add_argument("--warmup-worlds", type=int, default=6, help="x 2 random episodes stored before either run")
    ap.add_argument("--only", choices=("protocols",), help="only the protocol runs")
    ap.add_argument("--set", action="append", metavar="KEY=VALUE", help="config overrides of the protocol runs")
    args = ap.parse_args()
    torch.set_num_threads(1)
    figures: dict[str, float] = {}
    protocols(args, figures)
    if args.only == "protocols":
        print(json.dumps(figures))
        return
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
