"""The realism of the simulated robot: movers, the pose estimate, the command latency and the model spread."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import replace

import numpy as np
import pybullet as p
from _sim_params import JACKAL, LIDAR, SIM, drive, open_world

from cbfsac_cli.config import load_config
from cbfsac_cli.geometry.movers import CircleMover, MoverField, MoverParams, SweepMover
from cbfsac_cli.sim.env import IDEAL, JackalSim, ModelSpread, Status, worst_braking
from cbfsac_cli.sim.odometry import OdometryNoise
from cbfsac_cli.sim.robot import WHEEL_LATERAL_FRICTION

MOVERS = MoverParams(count=4, radius=0.075, speed_min=0.25, speed_max=1.0, profiles=("sweep", "circle", "waypoints"),
                     start_clearance=1.0, goal_clearance=1.5, circle_radius_min=0.5, circle_radius_max=1.5,
                     x_margin=0.35, region_start_margin=1.0, region_goal_margin=0.5, sweep_overhang=0.5,
                     waypoint_leg_min=1.0)
ODOMETRY = OdometryNoise(rate_hz=50.0, wheel_radius_error=0.01, wheel_speed_noise=0.05, gyro_bias=0.0005,
                         gyro_noise=0.003)
SPREAD = ModelSpread(payload_kg=(0.0, 20.0), friction=(0.6, 1.0), torque_scale=(0.8, 1.0))


def _world():
    """A BARN-sized arena (x in [-4.5, 0], start (-2.25, 3), goal 10 m ahead) with no static obstacles."""
    return replace(open_world([], start=(-2.25, 3.0, math.pi / 2), goal=(-2.25, 13.0)), bounds=(-4.5, 0.0, 0.0, 13.5))


# ------------------------------------------------------------------------------------------------- movers
def test_mover_motion_and_scans_repeat_per_seed_and_differ_across_seeds() -> None:
    with JackalSim(_world(), JACKAL, replace(LIDAR, noise_std=0.01), SIM) as sim:
        runs = []
        for seed in (3, 3, 4):
            sim.reset(seed, MOVERS, "dynamic:1")
            res = drive(sim, (0.0, 0.0), 20)
            runs.append((sim.movers.positions(res[-1].time), res[-1].scan.ranges))
    assert np.array_equal(runs[0][0], runs[1][0]) and np.array_equal(runs[0][1], runs[1][1])
    assert not np.allclose(runs[0][0], runs[2][0])


def test_the_scan_sees_a_mover_where_pybullets_ray_test_does() -> None:
    with JackalSim(_world(), JACKAL, LIDAR, SIM) as sim:
        sim._parking = False  # every mover's body where the mover is, for PyBullet's rays (the test reaches in)
        sim.reset(0, MOVERS, "dynamic:7")
        res = drive(sim, (0.0, 0.0), 15)[-1]
        scan, client = res.scan, sim._client  # the test reaches into the sim for PyBullet's own rays
        origin = scan.origin
        z = LIDAR.mount_z
        start = np.column_stack([np.repeat(origin[None], scan.ranges.size, 0), np.full(scan.ranges.size, z)])
        angles = scan.world_angles
        end = start + 20.0 * np.column_stack([np.cos(angles), np.sin(angles), np.zeros_like(angles)])
        theirs = np.full(scan.ranges.size, LIDAR.range_max)
        movers = set(sim._mover_bodies)
        for k in range(0, angles.size, 256):
            for n, hit in enumerate(p.rayTestBatch(start[k:k + 256].tolist(), end[k:k + 256].tolist(),
                                                   physicsClientId=client)):
                if hit[0] in movers:
                    theirs[k + n] = hit[2] * 20.0
    seen = theirs < LIDAR.range_max
    assert seen.sum() > 5  # some beams do hit movers
    assert np.abs(scan.ranges[seen] - theirs[seen]).max() < 2e-3


def test_a_mover_hitting_a_robot_at_rest_is_a_collision() -> None:
    field = MoverField((SweepMover(speed=0.5, x_a=-3.5, x_b=-1.0, y=3.0, phase=0.0),), 0.075)
    with JackalSim(_world(), JACKAL, LIDAR, SIM) as sim:
        sim.reset(0, MOVERS, "x")
        sim._place_field(field)  # one mover on a known line through the robot (the test reaches in)
        results = drive(sim, (0.0, 0.0), 60)
    last = results[-1]
    assert last.status is Status.COLLISION and last.contact
    assert abs(last.state.x + 2.25) < 0.05 and abs(last.state.y - 3.0) < 0.05  # the robot had not moved
    assert last.clearance < 0.01


def test_a_mover_passing_the_robot_is_not_a_collision() -> None:
    field = MoverField((CircleMover(speed=1.0, cx=-2.25, cy=3.0, r=0.7, phase=0.0, direction=1),), 0.075)
    with JackalSim(_world(), JACKAL, LIDAR, SIM) as sim:
        sim.reset(0, MOVERS, "x")
        sim._place_field(field)  # circles 0.7 m from the base centre: 0.2 m off the chassis' corners
        results = drive(sim, (0.0, 0.0), 60)
    assert all(r.status is Status.RUNNING for r in results)
    assert min(r.clearance for r in results) > 0.1


def test_parking_the_movers_out_of_reach_changes_nothing() -> None:
    # Weaving through 8 movers (seeds 1 and 9: passes within 0.1 m, seed 11: a collision): trajectories, scans,
    # clearances and outcomes are the same bit for bit whether the bodies out of the robot's reach wait off the
    # arena or follow their movers.
    runs = []
    for parking in (True, False):
        with JackalSim(_world(), JACKAL, LIDAR, SIM, dataclasses.replace(IDEAL, odometry=ODOMETRY)) as sim:
            sim._parking = parking  # the test reaches in: the GUI's setting
            out = []
            for seed in (1, 9, 11):
                res = sim.reset(seed, replace(MOVERS, count=8, start_clearance=0.8), f"dynamic:{seed}")
                for k in range(150):
                    res = sim.step(np.array([1.0 - res.sensed.estimate.v, 0.6 * math.sin(0.1 * k)]))
                    out.append((res.state.pose, res.clearance, res.status, res.scan.ranges.tobytes()))
                    if res.status is not Status.RUNNING:
                        break
            runs.append(out)
    assert runs[0] == runs[1]
    assert Status.COLLISION in {r[2] for r in runs[0]} and min(r[1] for r in runs[0]) < 0.1


def test_movers_never_start_on_the_robot_or_the_goal() -> None:
    world = _world()
    with JackalSim(world, JACKAL, LIDAR, SIM) as sim:
        for seed in range(20):
            sim.reset(seed, replace(MOVERS, count=8), f"dynamic:{seed}")
            xy = sim.movers.positions(0.0)
            assert (np.hypot(*(xy - np.array(world.start[:2])).T) >= MOVERS.start_clearance).all()
            assert (np.hypot(*(xy - np.array(world.goal)).T) >= MOVERS.goal_clearance).all()


# ------------------------------------------------------------------------------------------ the estimate
def test_ideal_reports_the_true_pose_and_realism_an_estimate_near_it() -> None:
    with JackalSim(_world(), JACKAL, LIDAR, SIM) as ideal:
        ideal.reset(0)
        res = drive(ideal, (1.0, 0.3), 30)[-1]
    est = res.sensed.estimate
    assert (est.x, est.y, est.theta, est.v) == (res.state.x, res.state.y, res.state.theta, res.state.v)
    with JackalSim(_world(), JACKAL, LIDAR, SIM, dataclasses.replace(IDEAL, odometry=ODOMETRY)) as real:
        real.reset(0)
        res = drive(real, (1.0, 0.3), 30)[-1]
    est = res.sensed.estimate
    gap = math.hypot(est.x - res.state.x, est.y - res.state.y)
    assert 1e-4 < gap < 0.3  # an estimate, not the truth, and not a wild one after ~3 m
    # the scan is placed at the estimate: its origin is the estimate's sensor position
    expected = np.array([est.x + LIDAR.mount_x * math.cos(est.theta), est.y + LIDAR.mount_x * math.sin(est.theta)])
    assert np.allclose(res.scan.origin, expected) and res.scan.heading == est.theta


def test_heading_drift_at_rest_follows_the_configured_gyro_bias_and_noise() -> None:
    """At rest the wheels read ~0 and the gyro integrates bias + noise: after T s the heading error of many
    episodes has std sqrt((b T)^2 + n^2 T dt) (b the bias std, n the per-tick noise std, dt the tick)."""
    noise = replace(ODOMETRY, gyro_bias=0.002, gyro_noise=0.02)
    errors = []
    t_end = 5.0
    with JackalSim(_world(), JACKAL, LIDAR, SIM, dataclasses.replace(IDEAL, odometry=noise)) as sim:
        for seed in range(60):
            sim.reset(seed)
            res = drive(sim, (0.0, 0.0), int(t_end * SIM.control_hz))[-1]
            errors.append(res.sensed.estimate.theta - res.state.theta)
    dt = 1.0 / noise.rate_hz
    expected = math.sqrt((noise.gyro_bias * t_end) ** 2 + noise.gyro_noise**2 * t_end * dt)
    assert abs(float(np.mean(errors))) < 3 * expected / math.sqrt(len(errors))
    assert 0.7 * expected < float(np.std(errors)) < 1.3 * expected


def test_distance_error_follows_the_wheel_radius_error() -> None:
    """Driving straight, the estimated distance is off by the drawn radius scale (plus slip, small here)."""
    noise = replace(ODOMETRY, wheel_radius_error=0.05, gyro_bias=0.0, gyro_noise=0.0)
    ratios, scales = [], []
    with JackalSim(_world(), JACKAL, LIDAR, SIM, dataclasses.replace(IDEAL, odometry=noise)) as sim:
        for seed in range(12):
            sim.reset(seed)
            res = drive(sim, (1.0, 0.0), 30)[-1]
            truth = res.state.y - 3.0
            ratios.append((res.sensed.estimate.y - 3.0) / truth)
            scales.append(sim.draws["odometry_radius_scale"])
    assert np.allclose(ratios, scales, atol=0.01)
    assert 0.02 < float(np.std(scales)) < 0.09


# ------------------------------------------------------------------------------------------ the latency
def test_a_command_acts_exactly_latency_later() -> None:
    def wheel_targets(latency: float) -> list[float]:
        with JackalSim(_world(), JACKAL, LIDAR, SIM, dataclasses.replace(IDEAL, latency_s=latency)) as sim:
            sim.reset(0)
            body = sim._body
            seen = []
            original = body.drive
            body.drive = lambda v, w, dt: (seen.append(v), original(v, w, dt))  # type: ignore[method-assign]
            sim.step(np.array([2.0, 0.0]))
            sim.step(np.array([2.0, 0.0]))
            sim.step(np.array([2.0, 0.0]))
        return seen

    steps = int(SIM.physics_hz / SIM.control_hz)
    at_once, late = wheel_targets(0.0), wheel_targets(0.15)
    assert at_once[0] > 0.0
    assert late[:15] == [0.0] * 15 and late[15] > 0.0  # 0.15 s = 15 physics steps, not one more or less
    assert late[15:15 + steps] == at_once[:steps]  # the first cycle's command, intact


# ---------------------------------------------------------------------------------------- the spread
def test_model_spread_draws_are_seeded_and_within_their_ranges() -> None:
    with JackalSim(_world(), JACKAL, LIDAR, SIM, dataclasses.replace(IDEAL, spread=SPREAD)) as sim:
        draws = []
        for seed in (0, 0, 1, 2, 3, 4, 5):
            sim.reset(seed)
            draws.append(dict(sim.draws))
            body = sim._body
            assert math.isclose(p.getDynamicsInfo(body.body, -1, physicsClientId=sim._client)[0],
                                JACKAL.mass * 0.88 + draws[-1]["payload_kg"], rel_tol=1e-5)  # the URDF: 6 digits
    assert draws[0] == draws[1] and draws[0] != draws[2]
    for d in draws:
        assert 0.0 <= d["payload_kg"] <= 20.0 and 0.6 <= d["floor_friction"] <= 1.0
        assert 0.8 <= d["torque_scale"] <= 1.0
    with JackalSim(_world(), JACKAL, LIDAR, SIM, IDEAL) as sim:
        sim.reset(0)
        assert sim.draws == {}


def test_the_barriers_braking_budget_holds_at_the_worst_robot_of_the_spread() -> None:
    """The heaviest payload on the weakest motors, on the slickest and the nominal floor, with the shipped
    latency: braking at a_max from 1, 1.5 and 2 m/s stops within the distance the barrier budgets,
    v (zcbf.reaction_time + robot.latency_s) + v^2 / (2 zcbf.a_brake) (configs/default.toml)."""
    cfg = load_config()
    a_brake, reaction = cfg.zcbf.a_brake, cfg.zcbf.reaction_time + cfg.robot.latency_s
    assert worst_braking(JACKAL, SPREAD, WHEEL_LATERAL_FRICTION) >= a_brake
    for friction in (0.6, 1.0):
        worst = ModelSpread(payload_kg=(20.0, 20.0), friction=(friction, friction), torque_scale=(0.8, 0.8))
        realism = dataclasses.replace(IDEAL, latency_s=cfg.robot.latency_s, spread=worst)
        with JackalSim(_world(), JACKAL, LIDAR, replace(SIM, timeout_s=30.0), realism) as sim:
            for target in (1.0, 1.5, 2.0):
                res = sim.reset(0)
                for _ in range(60):
                    res = sim.step(np.array([min(JACKAL.a_max, (target - res.state.v) * SIM.control_hz), 0.0]))
                    if res.state.v >= target - 0.05:
                        break
                v0, y0 = res.state.v, res.state.y
                assert v0 >= target - 0.05  # the heavy robot still reaches the speed it must brake from
                for _ in range(40):
                    res = sim.step(np.array([-JACKAL.a_max, 0.0]))
                stop = res.state.y - y0
                assert abs(res.state.v) < 0.05
                assert stop <= v0 * reaction + v0 * v0 / (2.0 * a_brake), (friction, target, stop)
