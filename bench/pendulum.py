"""Learning sanity check: the project's SACAgent on gymnasium's Pendulum-v1 (obs 3, action 1 in [-2, 2] N m).

Protocol: `--warmup` uniform random steps, then one update per environment step on a batch sampled uniformly
from all transitions so far; score = mean return of the last 10 episodes (200 steps each). Well-tuned SAC
reaches about -200 (random play scores about -1200). Episodes end only by the 200-step time limit, which is a
truncation: done stays 0 and the critic bootstraps, exactly as for a timeout in the robot episodes.

Run: .venv/bin/python bench/pendulum.py [--steps 20000]. Prints progress, then exactly one JSON line.
"""

from __future__ import annotations

import argparse
import json
import time

import gymnasium as gym
import numpy as np
import torch

from cbfsac_cli.rl.alpha_update import rescale_action
from cbfsac_cli.rl.sac import Batch, SACAgent, SACParams


class ReplayBuffer:
    """Fixed-capacity numpy ring buffer with uniform sampling (the robot's replay lives in store/)."""

    def __init__(self, capacity: int, obs_dim: int, act_dim: int, rng: np.random.Generator) -> None:
        self.s = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.a = np.zeros((capacity, act_dim), dtype=np.float32)
        self.r = np.zeros(capacity, dtype=np.float32)
        self.s_next = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.done = np.zeros(capacity, dtype=np.float32)
        self.capacity, self.size, self.cursor, self.rng = capacity, 0, 0, rng

    def add(self, s: np.ndarray, a: np.ndarray, r: float, s_next: np.ndarray, done: bool) -> None:
        i = self.cursor
        self.s[i], self.a[i], self.r[i], self.s_next[i], self.done[i] = s, a, r, s_next, float(done)
        self.cursor = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, n: int) -> Batch:
        idx = self.rng.integers(0, self.size, size=n)
        return Batch(self.s[idx], self.a[idx], self.r[idx], self.s_next[idx], self.done[idx])


def run(steps: int, warmup: int, batch_size: int, seed: int) -> dict[str, float]:
    env = gym.make("Pendulum-v1")
    low, high = float(env.action_space.low[0]), float(env.action_space.high[0])
    params = SACParams(hidden_sizes=(256, 256), lr=3e-4, gamma=0.99, tau=0.005, target_entropy=-1.0,
                       initial_beta=1.0)
    agent = SACAgent(3, 1, params, seed)
    rng = np.random.default_rng(seed)
    buffer = ReplayBuffer(steps, 3, 1, rng)
    obs, _ = env.reset(seed=seed)
    returns: list[float] = []
    episode_return, start = 0.0, time.perf_counter()
    for step in range(steps):
        action = rng.uniform(-1.0, 1.0, size=1) if step < warmup else agent.act(obs, deterministic=False)
        torque = rescale_action(action, low, high).astype(np.float32)  # [N m]
        next_obs, reward, terminated, truncated, _ = env.step(torque)
        buffer.add(obs, action, float(reward), next_obs, terminated)  # truncation is not terminal
        episode_return += float(reward)
        obs = next_obs
        if terminated or truncated:
            returns.append(episode_return)
            if len(returns) % 10 == 0:
                elapsed = time.perf_counter() - start
                print(f"step {step + 1:6d}  episodes {len(returns):4d}  mean return (last 10) "
                      f"{np.mean(returns[-10:]):8.1f}  beta {agent.beta:.3f}  {elapsed:6.0f} s", flush=True)
            obs, _ = env.reset()
            episode_return = 0.0
        if step >= warmup:
            agent.update(buffer.sample(batch_size))
    elapsed = time.perf_counter() - start
    return {"mean_return_last10": float(np.mean(returns[-10:])), "episodes": float(len(returns)),
            "updates": float(agent.n_updates), "wall_s": elapsed, "ms_per_step": 1e3 * elapsed / steps}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--warmup", type=int, default=1_000)
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    result = run(args.steps, args.warmup, args.batch_size, args.seed)
    header = {"bench": "pendulum", "steps": args.steps, "warmup": args.warmup, "batch_size": args.batch_size,
              "seed": args.seed}
    print(json.dumps({**header, **{k: round(v, 3) for k, v in result.items()}}))


if __name__ == "__main__":
    main()
