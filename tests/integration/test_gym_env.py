"""The episode loop as a Gymnasium environment (cbfsac_cli.gym): Gymnasium's own checker, seeded repeatability,
the episode's end and its transitions in the store, and the project's SAC learning through it."""

from __future__ import annotations

from pathlib import Path

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from sqlalchemy import func, select

import cbfsac_cli.gym  # noqa: F401 - registers the id
from cbfsac_cli.gym import ENV_ID, AlphaAdaptationEnv
from cbfsac_cli.rl.sac import Batch, SACAgent, SACParams
from cbfsac_cli.store import open_store, record_episode, start_run
from cbfsac_cli.store.models import Transition

#: A short episode: the timeout truncates it after 3 s (30 cycles at 10 Hz). The MPC's time budget off: over
#: it the solver keeps its previous plan, so on a loaded machine the episode would depend on the clock.
SHORT = ["episode.timeout_s=3", "mpc.time_budget_ms=100000"]


@pytest.fixture
def env() -> AlphaAdaptationEnv:
    made = AlphaAdaptationEnv(controller="mpc", worlds="own:0,1", overrides=SHORT)
    yield made
    made.close()


def test_the_environment_passes_gymnasiums_checker(env: AlphaAdaptationEnv) -> None:
    check_env(env, skip_render_check=True)


def test_it_is_registered_and_made_by_id() -> None:
    made = gymnasium.make(ENV_ID, controller="pd", worlds="own:0", overrides=SHORT)
    try:
        obs, info = made.reset(seed=3)
        assert made.observation_space.contains(obs) and info["outcome"] is None
        assert made.unwrapped.controller_name == "pd"
    finally:
        made.close()


def test_a_seeded_reset_repeats_the_episode_exactly(env: AlphaAdaptationEnv) -> None:
    actions = np.linspace(-1.0, 1.0, 12, dtype=np.float32)

    def rollout() -> tuple[np.ndarray, list[float], list[float]]:
        obs, _ = env.reset(seed=11)
        rewards, alphas = [], []
        for a in actions:
            obs, r, *_, info = env.step(np.array([a]))
            rewards.append(r)
            alphas.append(info["alpha"])
        return obs, rewards, alphas

    first, second = rollout(), rollout()
    np.testing.assert_array_equal(first[0], second[0])
    assert first[1] == second[1] and first[2] == second[2]


def test_the_action_moves_alpha_within_the_controllers_bounds(env: AlphaAdaptationEnv) -> None:
    env.reset(seed=0)
    b = env.bounds
    _, _, _, _, up = env.step(np.array([1.0]))
    assert up["alpha_dot"] == pytest.approx(b.alpha_dot_max) and b.alpha_min <= up["alpha"] <= b.alpha_max
    for _ in range(5):
        *_, down = env.step(np.array([-1.0]))
    assert down["alpha_dot"] == pytest.approx(b.alpha_dot_min) and down["alpha"] < up["alpha"]
    *_, clipped = env.step(np.array([7.0]))  # outside the Box: clipped to +1, not an error
    assert clipped["alpha_dot"] == pytest.approx(b.alpha_dot_max)


def test_the_timeout_truncates_and_the_transitions_land_in_the_store(env: AlphaAdaptationEnv, tmp_path: Path) -> None:
    env.reset(seed=5)
    steps, terminated, truncated = 0, False, False
    while not (terminated or truncated):
        _, _, terminated, truncated, info = env.step(env.action_space.sample())
        steps += 1
        assert info["cost"] in (0.0, 1.0)
    assert truncated and not terminated and info["outcome"] == "timeout" and steps == 30
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.array([0.0]))
    result = env.episode_result
    assert result is not None and result.transitions is not None
    assert result.transitions["s"].shape == (steps, 9) and result.transitions["truncated"][-1]
    engine = open_store(f"sqlite:///{tmp_path / 'gym.db'}", create=True)
    run = start_run(engine, "collect", "gymnasium", {}, "0.1.0")
    record_episode(engine, run, result.meta, result.transitions, result.trace)
    with engine.connect() as conn:
        assert conn.execute(select(func.count()).select_from(Transition)).scalar_one() == steps


def test_the_projects_sac_trains_through_the_environment(env: AlphaAdaptationEnv) -> None:
    """A few hundred steps of SAC on the environment's (already scaled) observations: updates run, losses stay
    finite and the actor moves."""
    agent = SACAgent(9, 1, SACParams((32, 32), 1e-3, 0.99, 0.05, -1.0, 1.0), seed=0)
    rows: list[tuple[np.ndarray, float, float, np.ndarray, float]] = []
    obs, _ = env.reset(seed=1)
    probe = obs.copy()
    before = agent.act(probe, deterministic=True).copy()
    for _ in range(300):
        action = agent.act(obs, deterministic=False)
        nxt, r, terminated, truncated, _ = env.step(action)
        rows.append((obs, float(action[0]), r, nxt, float(terminated)))
        obs = env.reset()[0] if terminated or truncated else nxt
    rng = np.random.default_rng(0)
    for _ in range(50):
        pick = [rows[i] for i in rng.integers(len(rows), size=64)]
        s, a, r, s_next, done = (np.asarray(col, dtype=np.float32) for col in zip(*pick, strict=True))
        losses = agent.update(Batch(s=s, a=a[:, None], r=r, s_next=s_next, done=done))
        assert all(np.isfinite(v) for v in losses.values())
    assert not np.array_equal(agent.act(probe, deterministic=True), before)
