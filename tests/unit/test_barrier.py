"""The ZCBF forms (control.barrier): h, its gradient and Lie derivatives along the 2nd-order unicycle against finite
differences, for the paper's eq:h_func_def, the braking and the stopping forms; what makes the last two
safety-monotone, and the jump the stopping form removes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _control_helpers import D1, R_V, DiscField, WallField, random_disc_world
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from cbfsac_cli.config import load_config
from cbfsac_cli.control import unicycle
from cbfsac_cli.control.barrier import (
    SOFTMIN_SCALE,
    STOPPING_POINTS,
    Barrier,
    BrakingBarrier,
    PaperBarrier,
    StoppingBarrier,
    capsule_half_length,
    make_barrier,
)
from cbfsac_cli.control.unicycle import predict_step
from cbfsac_cli.errors import ConfigError
from cbfsac_cli.geometry.esdf import esdf_from_occupied
from cbfsac_cli.geometry.field import FieldSample

A_B = 2.0
PAPER = PaperBarrier(R_V, D1)
BRAKING = BrakingBarrier(R_V, A_B)
FORMS = pytest.mark.parametrize("barrier", [PAPER, BRAKING], ids=["paper", "braking"])


def _h_at(field, x: np.ndarray, barrier: Barrier = PAPER) -> float:
    return barrier.h(x, field.sample(x[0], x[1]))


def test_h_matches_the_paper_formula_on_a_wall() -> None:
    field = WallField(np.array([0.0, 1.0]), 0.0)  # obstacle below y = 0, d_o = y
    x = np.array([0.3, 1.5, math.pi / 2, 1.0])  # heading straight away from the wall
    expected = (1.5 - R_V) * math.exp(1.0 - 1.0 * D1)
    assert math.isclose(_h_at(field, x), expected, rel_tol=1e-12)


def test_h_is_smaller_heading_at_the_obstacle_and_faster() -> None:
    field = WallField(np.array([0.0, 1.0]), 0.0)
    away, toward = np.array([0.0, 1.0, math.pi / 2, 1.0]), np.array([0.0, 1.0, -math.pi / 2, 1.0])
    assert _h_at(field, toward) < _h_at(field, away)
    assert _h_at(field, np.array([0.0, 1.0, 0.0, 2.0])) < _h_at(field, np.array([0.0, 1.0, 0.0, 0.5]))


def test_h_changes_sign_at_the_safe_set_boundary() -> None:
    field = WallField(np.array([1.0, 0.0]), 0.0)
    assert _h_at(field, np.array([R_V + 1e-3, 0.0, 0.0, 1.0])) > 0.0
    assert _h_at(field, np.array([R_V - 1e-3, 0.0, 0.0, 1.0])) < 0.0


@FORMS
@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_grad_h_matches_central_differences(barrier: Barrier, seed: int) -> None:
    field, x = random_disc_world(seed)
    eps = 1e-6
    diffs = [_h_at(field, x + eps * e, barrier) - _h_at(field, x - eps * e, barrier) for e in np.eye(4)]
    numeric = np.array(diffs) / (2 * eps)
    analytic = barrier.grad_h(x, field.sample(x[0], x[1]))
    np.testing.assert_allclose(analytic, numeric, rtol=1e-5, atol=1e-6)


@FORMS
@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), a=st.floats(-3.0, 3.0), omega=st.floats(-1.8, 1.8))
def test_lie_derivatives_match_h_dot_along_the_dynamics(barrier: Barrier, seed: int, a: float, omega: float) -> None:
    field, x = random_disc_world(seed)
    u = np.array([a, omega])
    lf, lg = barrier.lie_derivatives(x, field.sample(x[0], x[1]))
    eps = 1e-6
    x_dot = unicycle.dynamics(x, u)
    h_dot = (_h_at(field, x + eps * x_dot, barrier) - _h_at(field, x - eps * x_dot, barrier)) / (2 * eps)
    assert math.isclose(lf + float(lg @ u), h_dot, rel_tol=1e-5, abs_tol=1e-6)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_lg_h_is_ordered_a_then_omega(seed: int) -> None:
    field, x = random_disc_world(seed)
    sample = field.sample(x[0], x[1])
    _, lg = PAPER.lie_derivatives(x, sample)
    dh = PAPER.grad_h(x, sample)
    assert lg[0] == dh[3] and lg[1] == dh[2]
    # Braking raises h whenever the robot is outside the obstacle set (d_o > r_v).
    if sample.d > R_V:
        assert lg[0] < 0.0


@FORMS
def test_the_hessian_term_matters(barrier: Barrier) -> None:
    """Dropping the Hessian gives a wrong L_f h near a curved obstacle: guard against that shortcut."""
    field = DiscField(np.array([[0.0, 0.0]]), np.array([0.5]))
    x = np.array([1.0, 0.2, 2.5, 1.5])
    sample = field.sample(x[0], x[1])
    lf, _ = barrier.lie_derivatives(x, sample)
    flat = type(sample)(d=sample.d, grad=sample.grad, hess=np.zeros((2, 2)))
    lf_flat, _ = barrier.lie_derivatives(x, flat)
    assert abs(lf - lf_flat) > 1e-2


# ------------------------------------------------------------------------------------------------ braking form
def test_braking_h_is_the_margin_left_after_braking() -> None:
    field = WallField(np.array([-1.0, 0.0]), -5.0)  # d_o = 5 - x
    x = np.array([2.0, 0.0, 0.0, 1.5])  # head-on at 1.5 m/s, 3 m from the wall
    sigma = 0.5 * (1.0 + math.sqrt(1.0 + 0.1**2))  # the smooth positive part of c = 1
    assert math.isclose(_h_at(field, x, BRAKING), 3.0 - R_V - sigma * 1.5**2 / (2 * A_B), rel_tol=1e-12)
    receding = np.array([2.0, 0.0, math.pi, 1.5])  # driving away: (almost) no braking distance to budget
    assert 3.0 - R_V - 2e-3 < _h_at(field, receding, BRAKING) < 3.0 - R_V


def test_braking_form_keeps_authority_on_the_boundary_where_the_paper_form_loses_it() -> None:
    """The paper form's L_g h carries (d_o - r_v): on the boundary it is 0 and no input can raise h. The braking
    form's dh/dv stays at -sigma(c) v / a_b while the robot closes in."""
    normal = np.array([-0.8, 0.6])
    field = WallField(normal, -5.0)  # d_o = n . p + 5
    x = np.array([*(normal * (R_V - 5.0)), 0.3, 1.2])  # d_o = r_v, heading into the wall at 1.2 m/s
    sample = field.sample(x[0], x[1])
    assert math.isclose(float(sample.d), R_V, abs_tol=1e-9)
    _, lg_paper = PAPER.lie_derivatives(x, sample)
    _, lg_brake = BRAKING.lie_derivatives(x, sample)
    assert np.allclose(lg_paper, 0.0, atol=1e-12)
    assert lg_brake[0] < -0.1


@settings(max_examples=100, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), omega=st.floats(-1.8, 1.8))
def test_full_braking_never_lowers_the_braking_h_against_a_wall(seed: int, omega: float) -> None:
    """The ZCBF condition of the braking form is feasible for every alpha >= 0 (near a straight wall): braking at
    a_max > a_b gives h_dot >= 0 whatever the heading and turn, so a smaller alpha never makes it infeasible."""
    rng = np.random.default_rng(seed)
    normal = rng.normal(size=2)
    normal /= np.linalg.norm(normal)
    field = WallField(normal, 0.0)
    x = np.array([*(normal * rng.uniform(R_V, 3.0)), rng.uniform(-math.pi, math.pi), rng.uniform(0.0, 2.0)])
    lf, lg = BRAKING.lie_derivatives(x, field.sample(x[0], x[1]))
    best = max(lf + float(lg @ [-3.0, w]) for w in (omega, 0.0))
    assert best >= -1e-9


def test_make_barrier_picks_the_form() -> None:
    assert isinstance(make_barrier("braking", R_V, D1, A_B), BrakingBarrier)
    assert isinstance(make_barrier("paper", R_V, D1, A_B), PaperBarrier)
    assert isinstance(make_barrier("stopping", R_V, D1, A_B), StoppingBarrier)
    with pytest.raises(ValueError, match="unknown barrier form"):
        make_barrier("cone", R_V, D1, A_B)


@settings(max_examples=100, deadline=None)
@given(a=st.floats(-5, 5), w=st.floats(-3, 3), theta=st.floats(-math.pi, math.pi), gamma=st.floats(-math.pi, math.pi))
def test_recovery_only_keeps_motion_that_opens_the_distance(a: float, w: float, theta: float, gamma: float) -> None:
    grad = np.array([math.cos(gamma), math.sin(gamma)])
    along = float(grad @ [math.cos(theta), math.sin(theta)])
    across = float(grad @ [-math.sin(theta), math.cos(theta)])
    u = BRAKING.recovery_input(np.array([a, w]), np.array([0.0, 0.0, theta, 0.5]), grad, -3.0, 3.0, 1.8)
    assert -3.0 <= u[0] <= 3.0 and abs(u[1]) <= 1.8
    if along <= 0.0:
        assert u[0] == -3.0  # heading into the obstacle: brake
    else:
        assert u[0] == np.clip(a, -3.0, 3.0)  # heading away: driving on opens the distance
    assert u[1] * across >= -1e-12  # never turns toward the obstacle
    if w * across > 1e-9:
        assert u[1] == np.clip(w, -1.8, 1.8)


@FORMS
@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_batch_h_and_grad_h_equal_the_per_state_functions(barrier: Barrier, seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = 7
    x = np.column_stack([rng.uniform(-2, 2, n), rng.uniform(-2, 2, n), rng.uniform(-4, 4, n), rng.uniform(0, 2, n)])
    d = rng.uniform(0.0, 2.0, n)
    grad = rng.normal(size=(n, 2))
    hess = rng.normal(size=(n, 2, 2))
    hs = barrier.h_batch(x, d, grad)
    gs = barrier.grad_h_batch(x, d, grad, hess)
    for k in range(n):
        sample = FieldSample(d=float(d[k]), grad=grad[k], hess=hess[k])
        assert math.isclose(hs[k], barrier.h(x[k], sample), rel_tol=1e-12, abs_tol=1e-12)
        np.testing.assert_allclose(gs[k], barrier.grad_h(x[k], sample), rtol=1e-12, atol=1e-12)


# ---------------------------------------------------------------------------------------------- stopping form
STOPPING = StoppingBarrier(R_V, A_B, reaction_time=0.1)


def _stopping_h(field, x: np.ndarray) -> float:
    return float(STOPPING.linearise(np.asarray(x, dtype=float)[None], field)[0][0])


def test_stopping_h_at_rest_is_the_clearance_and_moving_it_reads_the_path_ahead() -> None:
    field = WallField(np.array([0.0, 1.0]), 0.0)  # d_o = y
    assert math.isclose(_stopping_h(field, np.array([0.0, 1.0, -math.pi / 2, 0.0])), 1.0 - R_V, abs_tol=1e-12)
    # heading at the wall at 1 m/s: the path ends L = 0.1 + 1 / 4 = 0.35 m closer, h within tau log K of that
    h = _stopping_h(field, np.array([0.0, 1.0, -math.pi / 2, 1.0]))
    assert 1.0 - 0.35 - R_V <= h <= 1.0 - 0.35 - R_V + SOFTMIN_SCALE * math.log(STOPPING_POINTS) + 1e-12
    # parallel to it, every point has the same clearance: exactly d_o - r_v
    assert math.isclose(_stopping_h(field, np.array([0.0, 1.0, 0.0, 2.0])), 1.0 - R_V, abs_tol=1e-12)


@settings(max_examples=100, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_stopping_h_exceeds_the_centres_clearance_by_less_than_the_sensing_margin(seed: int) -> None:
    field, x = random_disc_world(seed)
    optimism = SOFTMIN_SCALE * math.log(STOPPING_POINTS)
    assert _stopping_h(field, x) <= float(field.distance(x[None, :2])[0]) - R_V + optimism + 1e-12
    assert optimism < load_config().zcbf.sensing_margin


@pytest.mark.parametrize("footprint", ["disc", "capsule"])
@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_stopping_grad_h_matches_central_differences(footprint: str, seed: int) -> None:
    barrier = STOPPING if footprint == "disc" else StoppingBarrier(0.25, A_B, 0.1, half_length=0.126)
    field, x = random_disc_world(seed)
    x[3] = max(x[3], 0.05)  # L(v) has a kink at rest

    def h(z: np.ndarray) -> float:
        return float(barrier.linearise(z[None], field)[0][0])

    eps = 1e-6
    numeric = np.array([h(x + eps * e) - h(x - eps * e) for e in np.eye(4)])
    _, grad, _ = barrier.linearise(x[None], field)
    # the disc field's own kinks (ridges between discs) can fall between two points of the path: rare, and then
    # the numeric difference straddles it
    np.testing.assert_allclose(grad[0], numeric / (2 * eps), rtol=1e-4, atol=1e-5)


def test_stopping_h_is_continuous_where_the_nearest_obstacle_changes() -> None:
    """Passing the end of a wall segment at speed, the braking form's closing cosine turns from 0 to 1 within a
    few cm and h falls by most of the stopping distance; the stopping form changes by no more than the motion."""
    field = DiscField(np.array([[0.0, 0.0], [1.2, 1.0]]), np.array([0.5, 0.1]))  # a post ahead beside a disc
    xs = [np.array([x0, 0.9, 0.0, 2.0]) for x0 in np.linspace(-0.6, 0.6, 121)]  # 1 cm steps along y = 0.9
    stopping = np.array([_stopping_h(field, x) for x in xs])
    braking = np.array([_h_at(field, x, BRAKING) for x in xs])
    assert np.abs(np.diff(stopping)).max() < 0.04  # 1 cm of travel moves the far end 1 cm
    assert np.abs(np.diff(braking)).max() > 0.1  # the jump this form removes


@settings(max_examples=300, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_full_braking_keeps_the_stopping_h_among_discs(seed: int) -> None:
    """One control step of hardest braking (a = -a_max, omega = 0) on the prediction model never lowers h by
    more than the soft minimum's slack: the new stopping path lies inside the old one, whatever the obstacles."""
    field, x = random_disc_world(seed)
    # inside C, where the condition acts: deep inside a disc the five samples alias its interior (a clean-clone
    # run found h = -0.74 m falling to -0.77 m)
    assume(_stopping_h(field, x) >= 0.0)
    x1 = predict_step(x, np.array([-3.0, 0.0]), 0.1)
    x1[3] = max(x1[3], 0.0)  # the speed floor v_min = 0
    assert _stopping_h(field, x1) >= _stopping_h(field, x) - SOFTMIN_SCALE * math.log(STOPPING_POINTS) - 1e-9


def test_the_stopping_form_needs_the_discrete_rows() -> None:
    with pytest.raises(ConfigError, match="zcbf.form = 'stopping' reads the field along the stopping path"):
        load_config(overrides=["zcbf.form=stopping", "mpc.barrier_form=continuous"])


@settings(max_examples=100, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), a=st.floats(-3.0, 3.0), w=st.floats(-1.8, 1.8))
def test_one_step_row_is_the_step_of_h_linearised_in_the_input(seed: int, a: float, w: float) -> None:
    """The PD's one-step row equals h(x_k+1) - target over dt at the input it was read at, and its input
    gradient is the finite difference of h over the step."""
    field, x = random_disc_world(seed)
    barrier = StoppingBarrier(R_V, A_B, 0.1)
    u, dt, target = np.array([a, w]), 0.1, 0.05
    lf, lg = barrier.one_step_condition(x, u, field, target, dt)
    assert math.isclose(lf + lg @ u, (barrier.h_after(x, u, field, dt) - target) / dt, rel_tol=1e-9, abs_tol=1e-9)
    for i, eps in ((0, 1e-5), (1, 1e-6)):
        du = np.zeros(2)
        du[i] = eps
        fd = (barrier.h_after(x, u + du, field, dt) - barrier.h_after(x, u - du, field, dt)) / (2 * eps * dt)
        assert math.isclose(lg[i], fd, rel_tol=1e-3, abs_tol=1e-4), (i, lg[i], fd)


def test_one_step_target_decays_h_and_caps_alpha_dt_at_one() -> None:
    barrier = StoppingBarrier(R_V, A_B, 0.1, recovery_rate=2.0)
    assert barrier.one_step_target(0.4, 4.0, 1.0, 0.1) == pytest.approx(0.24)
    assert barrier.one_step_target(0.4, 40.0, 1.0, 0.1) == pytest.approx(0.0)  # alpha dt > 1: only h >= 0
    assert barrier.one_step_target(-0.1, 4.0, 1.0, 0.1) == pytest.approx(-0.08)  # outside C: the recovery slope
    assert barrier.one_step_target(-0.1, 4.0, 0.1, 0.1) == pytest.approx(-0.1)  # at a crawl: must not fall


# ---------------------------------------------------------------------------------------------- capsule footprint
JACKAL_L, JACKAL_W, CAPSULE_R = 0.508, 0.430, 0.25
CAPSULE_L = capsule_half_length(JACKAL_L, JACKAL_W, CAPSULE_R)
CAPSULE = StoppingBarrier(CAPSULE_R, A_B, reaction_time=0.1, half_length=CAPSULE_L)


def _capsule_h(field, x: np.ndarray) -> float:
    return float(CAPSULE.linearise(np.asarray(x, dtype=float)[None], field)[0][0])


@settings(max_examples=200, deadline=None)
@given(u=st.floats(-1.0, 1.0), w=st.floats(-1.0, 1.0))
def test_the_capsule_covers_the_chassis(u: float, w: float) -> None:
    """Every point of the 0.508 x 0.430 m chassis lies within the capsule's radius of its segment [-l, l]."""
    px, py = 0.5 * JACKAL_L * u, 0.5 * JACKAL_W * w
    assert math.hypot(px - min(max(px, -CAPSULE_L), CAPSULE_L), py) <= CAPSULE_R + 1e-12
    assert 0.12 < CAPSULE_L < 0.13  # and no longer than it must be: the corner lies on the cap
    assert math.isclose(math.hypot(0.5 * JACKAL_L - CAPSULE_L, 0.5 * JACKAL_W), CAPSULE_R)


def test_a_capsule_radius_below_the_half_width_cannot_cover() -> None:
    with pytest.raises(ValueError, match="cannot cover a chassis 0.43 m wide"):
        capsule_half_length(JACKAL_L, JACKAL_W, 0.2)
    assert capsule_half_length(JACKAL_L, JACKAL_W, 0.34) == 0.0  # circumscribing: a disc


def test_capsule_h_at_rest_reads_the_heading() -> None:
    """Beside a wall the capsule's clearance is d_o - r alongside it, d_o - l - r facing it (within the soft
    minimum's tau log K), and turning toward the wall lowers h: what lets a narrow gap pass lengthwise only."""
    field = WallField(np.array([0.0, 1.0]), 0.0)  # d_o = y
    along = _capsule_h(field, np.array([0.0, 0.5, 0.0, 0.0]))
    facing = _capsule_h(field, np.array([0.0, 0.5, -math.pi / 2, 0.0]))
    assert math.isclose(along, 0.5 - CAPSULE_R, abs_tol=1e-12)
    slack = SOFTMIN_SCALE * math.log(CAPSULE.s.size)
    assert 0.5 - CAPSULE_L - CAPSULE_R <= facing <= 0.5 - CAPSULE_L - CAPSULE_R + slack
    # the disc of r_v fits nowhere the capsule does not, and the capsule fits a gap the disc does not
    assert _stopping_h(field, np.array([0.0, 0.3, 0.0, 0.0])) < 0.0 < _capsule_h(field, np.array([0.0, 0.3, 0.0, 0.0]))


@settings(max_examples=300, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_full_braking_keeps_the_capsule_h_among_discs(seed: int) -> None:
    """The capsule's swept region shrinks into itself under hardest braking too (its rear end moves forward by
    the step, its front end back by more), so the condition stays satisfiable at every alpha."""
    field, x = random_disc_world(seed)
    assume(_capsule_h(field, x) >= 0.0)  # inside C: deep inside a disc the seven samples alias its interior
    x1 = predict_step(x, np.array([-3.0, 0.0]), 0.1)
    x1[3] = max(x1[3], 0.0)
    assert _capsule_h(field, x1) >= _capsule_h(field, x) - SOFTMIN_SCALE * math.log(CAPSULE.s.size) - 1e-9


def test_the_config_builds_the_capsule_for_the_stopping_form_only() -> None:
    from cbfsac_cli.runtime import params

    cfg = load_config()
    barrier = params.barrier(cfg)
    assert cfg.capsule and math.isclose(barrier.r_v, CAPSULE_R + cfg.zcbf.sensing_margin)
    assert math.isclose(barrier.half_length, CAPSULE_L)
    paper = load_config(overrides=["zcbf.form=paper", "mpc.barrier_form=continuous"])
    assert not paper.capsule and math.isclose(paper.barrier_radius, paper.robot.r_v + paper.zcbf.sensing_margin)
    circle = load_config(overrides=["zcbf.footprint=circle"])
    assert params.barrier(circle).half_length == 0.0
    with pytest.raises(ConfigError, match=r"zcbf.capsule_radius \(0.2\) must lie in \(robot.width / 2"):
        load_config(overrides=["zcbf.capsule_radius=0.2"])


def _numpy_linearise(barrier: StoppingBarrier, x: np.ndarray, field: object) -> tuple[np.ndarray, ...]:
    """StoppingBarrier.linearise as the numpy expressions the compiled kernels replaced, kept as the reference."""
    n, k = x.shape[0], barrier.s.size
    cos_t, sin_t = np.cos(x[:, 2]), np.sin(x[:, 2])
    ahead = np.maximum(x[:, 3], 0.0)
    length = ahead * barrier.reaction_time + ahead * ahead / (2.0 * barrier.a_brake)
    dlength = np.where(x[:, 3] > 0.0, barrier.reaction_time + ahead / barrier.a_brake, 0.0)
    half = barrier.half_length
    reach = (barrier.s[None, :] * (length[:, None] + 2.0 * half) - half if half > 0.0
             else barrier.s[None, :] * length[:, None])
    points = np.stack([x[:, :1] + reach * cos_t[:, None], x[:, 1:2] + reach * sin_t[:, None]], axis=2)
    d, grad, _ = field.samples(points.reshape(n * k, 2))
    d, gx, gy = d.reshape(n, k), grad[:, 0].reshape(n, k), grad[:, 1].reshape(n, k)
    least = d.min(axis=1)
    z = np.exp(-(d - least[:, None]) / barrier.tau)
    w = z / z.sum(axis=1, keepdims=True)
    h = least - barrier.tau * np.log(z.mean(axis=1)) - barrier.r_v
    along = gx * cos_t[:, None] + gy * sin_t[:, None]
    across = gy * cos_t[:, None] - gx * sin_t[:, None]
    s = barrier.s[None, :]
    grad_h = np.stack([(w * gx).sum(1), (w * gy).sum(1), (w * reach * across).sum(1),
                       dlength * (w * s * along).sum(1)], axis=1)
    return h, grad_h, least


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 25), points=st.sampled_from([2, 5, 7, 9, 12, 20, 140]),
       half_length=st.sampled_from([0.0, 0.126]))
def test_the_compiled_stopping_form_equals_its_numpy_form_bit_for_bit(seed: int, n: int, points: int,
                                                                      half_length: float) -> None:
    rng = np.random.default_rng(seed)
    field = esdf_from_occupied(rng.random((80, 80)) < 0.02, np.zeros(2), 0.05, 2.0)
    barrier = StoppingBarrier(0.25, 2.5, 0.1, 1.0, points=points, half_length=half_length)
    x = np.column_stack([rng.uniform(0.0, 4.0, n), rng.uniform(0.0, 4.0, n), rng.uniform(-4.0, 4.0, n),
                         rng.choice([-0.3, -0.0, 0.0, 0.7, 2.0], n) * rng.uniform(0.5, 1.0, n)])
    got = barrier.linearise(x, field)
    for value, expected in zip(got, _numpy_linearise(barrier, x, field), strict=True):
        assert np.array_equal(value, expected)
