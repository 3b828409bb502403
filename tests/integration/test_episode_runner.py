"""The closed loop: PD reaches the goal in an empty world; the ZCBF filter holds h >= 0 at a wall that the
unfiltered PD drives into; DWA reaches the goal on an easy world; transitions are whole."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cbfsac_cli import worldset
from cbfsac_cli.config import load_config
from cbfsac_cli.control.one_step import TOLERANCE
from cbfsac_cli.geometry.generator import configuration_space
from cbfsac_cli.geometry.world import World
from cbfsac_cli.runtime.execution.pool import EpisodeWorker, Job, WorkerSetup


def _world(grid: np.ndarray, world_id: int) -> World:
    grid = grid.astype(np.uint8)
    path = np.array([[15, c] for c in [0, *range(30)]], dtype=np.int64)
    return World("test", world_id, grid, configuration_space(grid), path)


def empty_world() -> World:
    grid = np.zeros((30, 30), dtype=np.uint8)
    grid[0, :] = grid[29, :] = 1
    return _world(grid, 0)


def wall_world() -> World:
    grid = np.zeros((30, 30), dtype=np.uint8)
    grid[0, :] = grid[29, :] = 1
    grid[:, 12] = 1  # a wall across the whole corridor, 5.175 + 1.8 = 6.975 m up
    return _world(grid, 1)


@pytest.fixture(scope="module")
def worker() -> EpisodeWorker:
    return EpisodeWorker(WorkerSetup.of(load_config(overrides=["episode.timeout_s=12.0"])))


def test_pd_reaches_the_goal_in_an_empty_world(worker: EpisodeWorker) -> None:
    result = worker.run(Job(world=empty_world(), controller="pd", cbf="none", trial=0, seed=1))
    assert result.meta["outcome"] == "success"
    assert 9.0 < result.meta["path_length"] < 11.5
    assert result.meta["barn_score"] > 0.2


def test_filter_keeps_h_nonnegative_where_unfiltered_pd_collides(worker: EpisodeWorker) -> None:
    bare = worker.run(Job(world=wall_world(), controller="pd", cbf="none", trial=0, seed=1))
    assert bare.meta["outcome"] == "collision"
    # alpha at its lower bound: with |a| <= 3 m/s^2 and d1 = 0.3 the set where the ZCBF-QP is feasible is only
    # invariant head-on from 1.5 m/s for alpha + 3 d1 below ~2.4 (alpha 4 cannot brake in time: docs/barrier-forms.md).
    safe = worker.run(Job(world=wall_world(), controller="pd", cbf="const", trial=0, seed=1, alpha=1.5))
    assert safe.meta["outcome"] == "timeout"  # it stops in front of the wall and waits
    # Up to discretisation: the sensed d_o is quantised to the 0.05 m map cell, so h may end one cell below 0.
    h = safe.trace["h"]
    assert h.min() > -0.05
    assert safe.meta["min_clearance"] > 0.0
    assert safe.meta["interventions"] > 0


def test_mpc_with_zcbf_stops_at_the_wall(worker: EpisodeWorker) -> None:
    safe = worker.run(Job(world=wall_world(), controller="mpc", cbf="const", trial=0, seed=1, alpha=0.5))
    assert safe.meta["outcome"] == "timeout"
    assert safe.trace["h"].min() > -0.05


def test_dwa_reaches_the_goal_on_an_easy_world() -> None:
    easy = {w.world_id: w for w in worldset.load_project_worlds()}[7]
    worker = EpisodeWorker(WorkerSetup.of(load_config(overrides=["episode.timeout_s=40.0"])))
    result = worker.run(Job(world=easy, controller="dwa", cbf="none", trial=0, seed=3))
    assert result.meta["outcome"] == "success"


def test_sac_collection_logs_whole_transitions(worker: EpisodeWorker) -> None:
    job = Job(world=empty_world(), controller="pd", cbf="sac", trial=0, seed=2, explore=True)
    result = worker.run(job)
    tr = result.transitions
    assert tr is not None
    n = result.meta["steps"]
    assert tr["s"].shape == (n, 9) and tr["s_next"].shape == (n, 9) and tr["a"].shape == (n,)
    np.testing.assert_array_equal(tr["s"][1:], tr["s_next"][:-1])  # s_{t+1} of one tuple is s_t of the next
    assert tr["done"][-1] == (result.meta["outcome"] in ("success", "collision"))
    assert not tr["done"][:-1].any() and tr["truncated"].sum() == int(result.meta["outcome"] == "timeout")
    alpha, bounds = tr["s"][:, 7], load_config().zcbf.pd
    assert alpha.min() >= bounds.alpha_min - 1e-9 and alpha.max() <= bounds.alpha_max + 1e-9
    assert alpha[0] == bounds.alpha_max


def test_the_default_reward_ranks_a_run_to_the_goal_above_a_wait_at_a_wall(worker: EpisodeWorker) -> None:
    """Each episode logs its discounted return under the configured reward. With the defaults (progress as
    speed along the route, the shaped d_o term, a goal reward and a time cost) the PD that reaches the goal
    returns more than the filtered PD held at rest before a wall, which the paper's reward ranked the other way
    round (+mu_d d_o every step while nothing moves): the wait pays the time cost every cycle and never the goal."""
    goal = worker.run(Job(world=empty_world(), controller="pd", cbf="const", trial=0, seed=1, alpha=1.0))
    wait = worker.run(Job(world=wall_world(), controller="pd", cbf="const", trial=0, seed=1, alpha=1.0))
    assert (goal.meta["outcome"], wait.meta["outcome"]) == ("success", "timeout")
    assert goal.meta["extra"]["return"] > 2.0 * wait.meta["extra"]["return"]
    terms, wait_terms = goal.meta["extra"]["reward_terms"], wait.meta["extra"]["reward_terms"]
    cfg = worker.config("jackal")
    assert terms["r_goal"] == cfg.reward.goal and wait_terms["r_goal"] == 0.0 and terms["r_rho"] > 0.0
    assert wait_terms["r_time"] == pytest.approx(-cfg.reward.time_cost * wait.meta["steps"], abs=0.01)
    # the paper's loop on the ideal robot, held at the wall (no deadlock manoeuvre: its steps meet their own
    # floor, not the row); under realism psi also charges what the pose estimate and the latency do to h
    paper = EpisodeWorker(WorkerSetup.of(load_config([Path("paper"), Path("ideal")],
                                                     overrides=["episode.timeout_s=12.0", "unstick.enabled=false"])))
    goal_p = paper.run(Job(world=empty_world(), controller="pd", cbf="const", trial=0, seed=1, alpha=1.0))
    wait_p = paper.run(Job(world=wall_world(), controller="pd", cbf="const", trial=0, seed=1, alpha=1.0))
    # at the applied input psi fires only on the certificate's round-off (inputs within TOLERANCE of the target)
    cfg_p = paper.config("jackal")
    round_off = cfg_p.reward.mu_h * wait_p.meta["steps"] * TOLERANCE / cfg_p.rates.control_dt
    assert abs(wait_p.meta["extra"]["reward_terms"]["r_psi"]) <= round_off
    assert wait_p.meta["extra"]["return"] > 0.5 * goal_p.meta["extra"]["return"]  # a wait earns like a run
