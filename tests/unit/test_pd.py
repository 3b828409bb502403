"""PD tracking controller (paper VI-B) on the ideal unicycle, with and without an actuator lag."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from _control_helpers import JACKAL_BOUNDS, PD_GAINS, DiscField, WallField, fast_into_clutter, random_disc_world
from hypothesis import given, settings
from hypothesis import strategies as st

from cbfsac_cli.config import load_config
from cbfsac_cli.control import unicycle
from cbfsac_cli.control.interface import Perception
from cbfsac_cli.control.one_step import TOLERANCE
from cbfsac_cli.control.pd import ReferencePoint, pd_control, reference_point, tracking_errors
from cbfsac_cli.control.trackers import PDController
from cbfsac_cli.planning.trajectory import Trajectory
from cbfsac_cli.runtime import params
from cbfsac_cli.runtime.params import barrier

DT = 0.1  # control period [s]
SUBSTEPS = 10


def _line(speed: float, duration: float) -> Trajectory:
    t = np.linspace(0.0, duration, int(duration / 0.05) + 1)
    return Trajectory.from_samples(0.0, t, np.column_stack([speed * t, np.zeros_like(t)]))


def _circle(radius: float, speed: float, duration: float) -> Trajectory:
    t = np.linspace(0.0, duration, int(duration / 0.05) + 1)
    phi = speed * t / radius
    return Trajectory.from_samples(0.0, t, np.column_stack([radius * np.sin(phi), radius * (1 - np.cos(phi))]))


def _track(traj: Trajectory, x0: np.ndarray, duration: float, lag: bool) -> list[tuple[float, float, float]]:
    """Closed loop; with lag the applied input is the previous cycle's command, rate-limited as the sim drive."""
    x, applied, pending = x0.astype(float), np.zeros(2), np.zeros(2)
    errors = []
    for k in range(int(duration / DT)):
        t = k * DT
        ref = reference_point(traj, t)
        errors.append(tracking_errors(x, ref))
        u = pd_control(x, ref, PD_GAINS, JACKAL_BOUNDS)
        if lag:  # one control period of delay, omega slewed at 6 rad/s^2 (the simulated drive's ramps, sim/robot.py)
            u, pending = pending, u
            u = np.array([u[0], applied[1] + np.clip(u[1] - applied[1], -6.0 * DT, 6.0 * DT)])
        applied = u
        for _ in range(SUBSTEPS):
            a = unicycle.speed_limited_accel(x[3], u[0], DT / SUBSTEPS, JACKAL_BOUNDS)
            x = unicycle.step(x, np.array([a, u[1]]), DT / SUBSTEPS)
    return errors


def _worst_after(errors: list, settle_s: float) -> np.ndarray:
    return np.abs(np.array(errors[int(settle_s / DT) :])).max(axis=0)


@pytest.mark.parametrize("lag", [False, True])
def test_tracks_a_straight_line_from_an_offset_start(lag: bool) -> None:
    traj = _line(speed=1.5, duration=14.0)
    errors = _track(traj, np.array([0.0, 0.4, 0.3, 0.0]), duration=12.0, lag=lag)
    s_e, y_e, theta_e = _worst_after(errors, settle_s=6.0)
    assert s_e < 0.05 and y_e < 0.01 and theta_e < 0.01
    assert abs(errors[0][1]) == pytest.approx(0.4)  # it did start off the line


@pytest.mark.parametrize("lag", [False, True])
def test_tracks_a_circle(lag: bool) -> None:
    traj = _circle(radius=2.5, speed=1.5, duration=14.0)
    errors = _track(traj, np.array([0.0, -0.3, 0.0, 1.5]), duration=12.0, lag=lag)
    s_e, y_e, theta_e = _worst_after(errors, settle_s=5.0)
    assert s_e < 0.02 and y_e < 0.02 and theta_e < 0.02


def test_errors_are_in_the_reference_frame() -> None:
    ref = ReferencePoint(position=np.zeros(2), theta=math.pi / 2, v=1.0, a=0.0, omega=0.0)
    s_e, y_e, theta_e = tracking_errors(np.array([-0.5, 1.0, math.pi / 2 + 0.2, 1.0]), ref)
    assert s_e == pytest.approx(1.0) and y_e == pytest.approx(0.5) and theta_e == pytest.approx(0.2)


def test_commands_correct_toward_the_reference_and_respect_bounds() -> None:
    ref = ReferencePoint(position=np.zeros(2), theta=0.0, v=1.0, a=0.0, omega=0.0)
    left_and_behind = pd_control(np.array([-1.0, 0.5, 0.0, 0.5]), ref, PD_GAINS, JACKAL_BOUNDS)
    assert left_and_behind[0] > 0.0 and left_and_behind[1] < 0.0  # speed up, turn right
    far = pd_control(np.array([-50.0, 50.0, 3.0, 0.0]), ref, PD_GAINS, JACKAL_BOUNDS)
    assert abs(far[0]) <= JACKAL_BOUNDS.a_max and abs(far[1]) <= JACKAL_BOUNDS.omega_max


def test_feed_forward_alone_on_a_perfectly_tracked_circle() -> None:
    traj = _circle(radius=2.0, speed=1.0, duration=10.0)
    ref = reference_point(traj, 3.0)
    x = np.array([*ref.position, ref.theta, ref.v])
    u = pd_control(x, ref, PD_GAINS, JACKAL_BOUNDS)
    assert u[1] == pytest.approx(0.5, abs=1e-3) and abs(u[0]) < 1e-2


def _perception_at_wall(d_o: float, v: float, heading: float, cfg=None) -> Perception:
    """The loop's view at distance d_o [m] above the wall y = 0, speed v, heading [rad]."""
    field = WallField(np.array([0.0, 1.0]), 0.0)
    x = np.array([0.0, d_o, heading, v])
    sample = field.sample(0.0, d_o)
    h, lf, lg = barrier(cfg or load_config()).evaluate(x, field, sample)
    return Perception(x=x, field=field, d_o=d_o, grad=sample.grad, h=h, lf=lf, lg=lg, traj=_line(1.0, 4.0),
                      t=0.0, goal=np.array([10.0, 0.0]))


def _perception(field, x: np.ndarray, cfg=None) -> Perception:
    sample = field.sample(float(x[0]), float(x[1]))
    h, lf, lg = barrier(cfg or load_config()).evaluate(x, field, sample)
    return Perception(x=x, field=field, d_o=sample.d, grad=sample.grad, h=h, lf=lf, lg=lg, traj=_line(1.0, 4.0),
                      t=0.0, goal=np.array([10.0, 0.0]))


def test_pd_inside_the_barrier_radius_counts_infeasible_only_where_the_recovery_misses_the_condition() -> None:
    """The continuous row (pd.barrier_form = continuous) with its recovery outside C: at rest inside r_v +
    margin, standing still meets "h must not fall": not an infeasible cycle (it was counted as one every cycle,
    hundreds per episode). Closing in fast there, braking cannot meet it (at the nominal robot's a_brake 2.0:
    with the shipped 1.0 the row's braking term outgrows the approach)."""
    cfg = load_config([Path("ideal")], overrides=["pd.barrier_form=continuous"])
    pd = PDController(params.pd_setup(cfg))
    radius = pd.barrier.r_v
    at_rest = _perception_at_wall(radius - 0.01, 0.0, 0.0, cfg)
    step = pd.act(at_rest, np.array([1.0, 0.0]), 1.0)
    assert step.intervened and not step.infeasible
    closing = _perception_at_wall(radius - 0.01, 1.5, -math.pi / 2, cfg)
    step = pd.act(closing, np.array([1.0, 0.0]), 1.0)
    assert step.infeasible and step.u[0] < 0.0


@settings(max_examples=150, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), a=st.floats(-3.0, 3.0), w=st.floats(-1.8, 1.8), alpha=st.floats(0.5, 10.0))
def test_pd_one_step_row_holds_on_the_prediction_model(seed: int, a: float, w: float, alpha: float) -> None:
    """The default PD filter (pd.barrier_form = discrete) answers with an input whose step of the prediction
    model keeps h(x_k+1) >= (1 - alpha dt) h(x_k) up to the row's linearisation, wherever it reports the cycle
    feasible: the continuous row, read at x_k, let the robot step out of C 38 times in 25 episodes at 2 m/s."""
    field, x = random_disc_world(seed)
    pd = PDController(params.pd_setup(load_config()))
    p = _perception(field, x)
    step = pd.act(p, np.array([a, w]), alpha)
    if step.infeasible:
        return
    x1 = unicycle.predict_step(x, step.u, DT)
    h1 = pd.barrier.linearise(x1[None], field)[0][0]
    assert h1 >= pd.barrier.one_step_target(p.h, alpha, x[3], DT) - TOLERANCE, (p.h, h1, step.u)  # round-off


def test_pd_held_at_the_boundary_is_feasible_where_braking_meets_the_row_on_the_model() -> None:
    """Just outside C, rolling at 2 mm/s into a wall while u_Lambda drives on: braking meets "h must not fall"
    on the prediction model, so the cycle is feasible and the robot is not driven on (the linearised row alone,
    read at the nominal input, called such cycles infeasible: 480 in one held episode)."""
    pd = PDController(params.pd_setup(load_config()))
    p = _perception_at_wall(pd.barrier.r_v - 0.005, 0.002, -math.pi / 2)
    assert p.h < 0.0
    step = pd.act(p, np.array([3.0, 0.0]), 1.5)
    assert not step.infeasible and step.u[0] <= 0.0
    assert pd.barrier.h_after(p.x, step.u, p.field, DT) >= pd.barrier.one_step_target(p.h, 1.5, p.x[3], DT) - TOLERANCE


def test_pd_discrete_row_needs_alpha_dt_at_most_one_and_leaves_the_paper_form_its_recovery() -> None:
    from cbfsac_cli.errors import ConfigError

    with pytest.raises(ConfigError, match="zcbf.pd.alpha_max"):
        load_config(overrides=["zcbf.pd.alpha_max=16"])
    assert PDController(params.pd_setup(load_config())).one_step
    paper = load_config(overrides=["zcbf.form=paper"])
    assert not PDController(params.pd_setup(paper)).one_step  # its derivatives flip below 0


def test_pd_one_step_answer_passing_u_lambda_after_a_second_tangent_is_checked_on_the_model() -> None:
    """Traced PD collision (world 42, alpha 2): the first tangent row, read at u_Lambda = full throttle, had no
    feasible input; the second, read at that answer (full braking), passed u_Lambda, which was applied unchecked
    and took h from 0.02 to -0.19 in one step. Here the same: u_Lambda's step would leave h at -0.107."""
    field = DiscField(np.array([[0.521, 0.696], [0.787, 0.202], [0.735, -0.924], [1.187, 0.518], [1.733, -0.4]]),
                      np.array([0.068, 0.116, 0.171, 0.274, 0.257]))
    x = np.array([0.0, 0.0, -0.507, 1.457])
    ideal = load_config([Path("ideal")])  # traced before the barrier budgeted robot.latency_s
    pd = PDController(params.pd_setup(ideal))
    p = _perception(field, x, ideal)
    u_lambda, alpha = np.array([2.338, -0.419]), 1.66
    target = pd.barrier.one_step_target(p.h, alpha, x[3], DT)
    assert pd.barrier.h_after(x, u_lambda, field, DT) < target - 0.1
    step = pd.act(p, u_lambda, alpha)
    assert step.intervened and not step.infeasible and step.u[0] < u_lambda[0]
    assert pd.barrier.h_after(x, step.u, field, DT) >= target - TOLERANCE


@settings(max_examples=1500, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), a=st.floats(1.5, 3.0), w=st.floats(-1.8, 1.8), alpha=st.floats(0.5, 2.5))
def test_pd_one_step_row_holds_on_the_model_driving_fast_into_clutter(seed: int, a: float, w: float,
                                                                     alpha: float) -> None:
    """The property above where it is hardest: fast, throttle open, discs along the stopping path (about 1 in
    250 such cycles broke it before the fix above)."""
    world = fast_into_clutter(seed)
    if world is None:
        return
    field, x = world
    pd = PDController(params.pd_setup(load_config()))
    p = _perception(field, x)
    if p.h < 0.0:
        return
    step = pd.act(p, np.array([a, w]), alpha)
    if not step.infeasible:
        assert pd.barrier.h_after(x, step.u, field, DT) >= pd.barrier.one_step_target(p.h, alpha, x[3], DT) - TOLERANCE
