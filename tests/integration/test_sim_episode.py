"""The episode protocol: collisions, near misses, success, timeout, determinism, and the drive's limits."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from _sim_params import JACKAL, LIDAR, SIM, barn_world, drive, open_world

from cbfsac_cli.sim.env import JackalSim, Status


def test_driving_into_a_cylinder_is_a_collision() -> None:
    with JackalSim(open_world([[0.0, 1.5]]), JACKAL, LIDAR, SIM) as sim:
        sim.reset(0)
        results = drive(sim, (1.5, 0.0), 30)
    last = results[-1]
    assert last.status is Status.COLLISION and last.contact
    assert last.clearance < 0.01  # touching (signed distance ~0 or below)
    assert last.time < 2.5
    with pytest.raises(RuntimeError):
        sim.step(np.zeros(2))


def test_passing_a_cylinder_5cm_off_the_side_is_not_a_collision() -> None:
    # Half-width 0.215 m + 5 cm gap + 0.075 m radius.
    x = JACKAL.width / 2 + 0.05 + 0.075
    with JackalSim(open_world([[x, 1.5], [-x, 2.0]]), JACKAL, LIDAR, SIM) as sim:
        sim.reset(0)
        results = drive(sim, (1.0, 0.0), 35)
    assert all(r.status is Status.RUNNING and not r.contact for r in results)
    assert results[-1].state.y > 3.0  # it went past both
    min_clearance = min(r.clearance for r in results)
    assert 0.04 < min_clearance < 0.051


def test_success_near_the_goal_and_timeout() -> None:
    with JackalSim(open_world([], goal=(0.0, 2.0)), JACKAL, LIDAR, SIM) as sim:
        sim.reset(0)
        results = drive(sim, (2.0, 0.0), 30)
        assert results[-1].status is Status.SUCCESS
        assert math.hypot(results[-1].state.x, results[-1].state.y - 2.0) <= 1.0
    with JackalSim(open_world([]), JACKAL, LIDAR, replace(SIM, timeout_s=0.5)) as sim:
        sim.reset(0)
        results = drive(sim, (0.0, 0.0), 10)
        assert [r.status for r in results] == [Status.RUNNING] * 4 + [Status.TIMEOUT]
        assert math.isclose(results[-1].time, 0.5)


def test_same_seed_gives_a_bit_identical_trajectory() -> None:
    world = open_world([[0.6, 2.0], [-0.5, 3.0]])
    lidar = replace(LIDAR, noise_std=0.01)
    commands = [(3.0, 0.0)] * 5 + [(0.5, 1.2)] * 8 + [(-1.0, -1.8)] * 7

    def run(sim: JackalSim, seed: int) -> tuple[list, list]:
        sim.reset(seed)
        results = [sim.step(np.array(u)) for u in commands]
        return [r.state for r in results], [r.scan.ranges for r in results]

    with JackalSim(world, JACKAL, lidar, SIM) as a, JackalSim(world, JACKAL, lidar, SIM) as b:
        states_a, scans_a = run(a, 4)
        states_a2, scans_a2 = run(a, 4)  # same instance, after a reset
        states_b, scans_b = run(b, 4)  # a second client in the same process
        _, scans_c = run(b, 5)
    assert states_a == states_a2 == states_b
    assert all(np.array_equal(x, y) for x, y in zip(scans_a, scans_b, strict=True))
    assert all(np.array_equal(x, y) for x, y in zip(scans_a, scans_a2, strict=True))
    assert not all(np.array_equal(x, y) for x, y in zip(scans_a, scans_c, strict=True))


def test_jackal_reaches_v_max_and_turns_in_place() -> None:
    with JackalSim(open_world([]), JACKAL, LIDAR, SIM) as sim:
        sim.reset(0)
        speeds = [r.state.v for r in drive(sim, (JACKAL.a_max, 0.0), 15)]
        assert max(speeds) >= 0.97 * JACKAL.v_max
        assert max(speeds) <= JACKAL.v_max + 0.05
        sim.reset(0)
        results = drive(sim, (0.0, JACKAL.omega_max), 20)
    late = results[10:]
    rates = [r.state.omega for r in late]
    assert 0.85 * JACKAL.omega_max < np.mean(rates) <= 1.05 * JACKAL.omega_max
    drift = math.hypot(late[-1].state.x, late[-1].state.y)
    assert drift < 0.1  # in place: the centre barely moves


def test_slower_profile_limits_speed_and_turn_rate() -> None:
    spot_like = replace(JACKAL, name="spot", v_max=1.0, a_max=1.0, omega_max=1.0, omega_accel_max=2.0)
    with JackalSim(open_world([]), spot_like, LIDAR, SIM) as sim:
        sim.reset(0)
        speeds = [r.state.v for r in drive(sim, (3.0, 0.0), 20)]
        assert max(speeds) < 1.05 and speeds[4] < 0.6  # a clipped to 1 m/s^2
        sim.reset(0)
        rates = [r.state.omega for r in drive(sim, (0.0, 1.8), 15)]
        assert max(rates) < 1.05


def test_barn_start_pose_and_goal() -> None:
    world = barn_world(1)
    if world is None:
        pytest.skip("BARN grids or geometry/barn.py absent")
    with JackalSim(world, JACKAL, LIDAR, SIM) as sim:
        obs = sim.reset(0)
    assert math.isclose(obs.state.x, -2.25, abs_tol=1e-3) and math.isclose(obs.state.y, 3.0, abs_tol=1e-3)
    assert math.isclose(obs.state.theta, math.pi / 2, abs_tol=1e-3)
    assert obs.goal == (-2.25, 13.0) and obs.status is Status.RUNNING and obs.clearance > 0.3
    assert obs.scan.hits.sum() > 300
