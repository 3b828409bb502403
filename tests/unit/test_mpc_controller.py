"""The MPC adapter's certified first input (mpc.certify_first_input): the plan's barrier rows are tangents of
h at the previous plan, so its first input is checked on the prediction model as the PD's row is."""

from __future__ import annotations

import numpy as np
from _control_helpers import fast_into_clutter
from hypothesis import given, settings
from hypothesis import strategies as st

from cbfsac_cli.config import load_config
from cbfsac_cli.control.interface import Perception
from cbfsac_cli.control.one_step import TOLERANCE
from cbfsac_cli.control.trackers import MPCController
from cbfsac_cli.planning.trajectory import Trajectory
from cbfsac_cli.runtime import params
from cbfsac_cli.runtime.params import barrier

DT = 0.1  # control period [s]


def _perception(field, x: np.ndarray, heading: float) -> Perception:
    """The loop's view at x, the reference a straight 2 m/s line from x along `heading` [rad]."""
    sample = field.sample(float(x[0]), float(x[1]))
    h, lf, lg = barrier(load_config()).evaluate(x, field, sample)
    t = np.linspace(0.0, 4.0, 81)
    direction = np.array([np.cos(heading), np.sin(heading)])
    traj = Trajectory.from_samples(0.0, t, x[:2] + 2.0 * t[:, None] * direction)
    return Perception(x=x, field=field, d_o=sample.d, grad=sample.grad, h=h, lf=lf, lg=lg, traj=traj, t=0.0,
                      goal=x[:2] + 8.0 * direction)


@settings(max_examples=120, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), heading=st.floats(-0.8, 0.8), alpha=st.floats(0.1, 3.0))
def test_mpc_first_input_meets_the_one_step_condition_on_the_model(seed: int, heading: float, alpha: float) -> None:
    """Wherever the cycle is called feasible, the input sent to the robot keeps h(x_k+1) >= (1 - alpha dt) h(x_k)
    on the model: driving fast into discs that a 2 m/s reference runs through (without the certificate, the
    plan's first input missed it by up to 0.3 m at alpha 1, traced before collisions)."""
    world = fast_into_clutter(seed)
    if world is None:
        return
    field, x = world
    mpc = MPCController(params.mpc_setup(load_config()))
    p = _perception(field, x, heading)
    if p.h < 0.0:
        return
    step = mpc.act(p, mpc.nominal(p), alpha)
    if not step.infeasible:
        target = mpc.certificate.target(p.h, alpha, float(x[3]))
        assert mpc.certificate.h_after(x, step.u, field) >= target - TOLERANCE


def test_mpc_uncertified_keeps_the_plans_first_input_and_the_slack_as_its_verdict() -> None:
    """mpc.certify_first_input = false is the plain SQP (measured in docs/results.md's sweep): no certificate."""
    def mpc(*overrides: str) -> MPCController:
        return MPCController(params.mpc_setup(load_config(overrides=list(overrides))))

    assert mpc("mpc.certify_first_input=false").certificate is None
    assert mpc("mpc.barrier_form=continuous", "zcbf.form=braking").certificate is None
    assert mpc().certificate is not None
