"""alpha update (rl/alpha_update.py) and reward (rl/reward.py) on hand-computed cases."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from cbfsac_cli.rl.alpha_update import (
    AlphaBounds,
    action_from_alpha_dot,
    alpha_dot_from_action,
    initial_alpha,
    rescale_action,
    step_alpha,
)
from cbfsac_cli.rl.reward import (
    RewardWeights,
    bound_violation,
    cbf_violation,
    compute_reward,
    discounted_return,
    distance_term,
)

MPC = AlphaBounds(alpha_min=0.025, alpha_max=0.5, alpha_dot_min=-0.3, alpha_dot_max=0.3)
PD = AlphaBounds(alpha_min=1.5, alpha_max=8.0, alpha_dot_min=-4.0, alpha_dot_max=4.0)
WEIGHTS = RewardWeights(mu_d=5.0, mu_rho=12.0, mu_r=0.1, mu_b=20.0, mu_h=10.0, collision_reward=-100.0, d_o_cap=0.0)
DT = 0.1


def test_rescale_maps_unit_interval_onto_bounds() -> None:
    assert alpha_dot_from_action(-1.0, MPC) == pytest.approx(-0.3)
    assert alpha_dot_from_action(1.0, MPC) == pytest.approx(0.3)
    assert rescale_action(0.0, -1.0, 3.0) == pytest.approx(1.0)
    a = np.array([-1.0, -0.2, 0.7])
    np.testing.assert_allclose(action_from_alpha_dot(alpha_dot_from_action(a, PD), PD), a)
    assert torch.allclose(alpha_dot_from_action(torch.tensor([1.0]), PD), torch.tensor([4.0]))


def test_initial_alpha_is_alpha_max() -> None:
    assert initial_alpha(MPC) == 0.5 and initial_alpha(PD) == 8.0


def test_step_alpha_hand_computed() -> None:
    inside = step_alpha(0.3, -0.2, DT, MPC)
    assert inside.alpha_unclipped == pytest.approx(0.28) and inside.alpha == pytest.approx(0.28)
    above = step_alpha(0.5, 0.3, DT, MPC)
    assert above.alpha_unclipped == pytest.approx(0.53) and above.alpha == 0.5
    below = step_alpha(1.6, -4.0, DT, PD)
    assert below.alpha_unclipped == pytest.approx(1.2) and below.alpha == 1.5
    with pytest.raises(ValueError):
        step_alpha(0.3, 0.1, 0.0, MPC)


@given(
    alpha=st.floats(0.025, 0.5),
    unit_actions=st.lists(st.floats(-1.0, 1.0), min_size=1, max_size=50),
)
def test_alpha_stays_within_bounds(alpha: float, unit_actions: list[float]) -> None:
    for u in unit_actions:
        alpha_dot = alpha_dot_from_action(u, MPC)
        step = step_alpha(alpha, alpha_dot, DT, MPC)
        assert MPC.alpha_min <= step.alpha <= MPC.alpha_max
        assert step.alpha_unclipped == pytest.approx(alpha + alpha_dot * DT)
        # clipping only happens when the raw update leaves the bounds, and b says so
        clipped = step.alpha != step.alpha_unclipped
        assert clipped == (bound_violation(step.alpha_unclipped, MPC, DT) > 0)
        assert 0.0 <= bound_violation(step.alpha_unclipped, MPC, DT) <= 1.0 + 1e-9
        alpha = step.alpha


def test_bound_violation_hand_computed() -> None:
    assert bound_violation(0.3, MPC, DT) == 0.0
    assert bound_violation(0.53, MPC, DT) == pytest.approx(1.0)  # a full-rate step past alpha_max
    assert bound_violation(0.01, MPC, DT) == pytest.approx(0.015 / 0.03)


def test_psi_penalises_violation_not_satisfaction() -> None:
    assert cbf_violation(cbf_constraint=2.0, h=0.5) == 0.0  # constraint holds: no penalty
    assert cbf_violation(cbf_constraint=-0.4, h=0.5) == pytest.approx(0.4)
    assert cbf_violation(cbf_constraint=0.1, h=-0.2) == pytest.approx(0.2)  # outside the safe set
    assert cbf_violation(cbf_constraint=-0.4, h=-0.2) == pytest.approx(0.6)


def _reward(**overrides: object) -> tuple[float, dict[str, float]]:
    kwargs: dict[str, object] = dict(d_o=1.0, rho=0.5, alpha_dot=0.2, alpha_unclipped=0.3, bounds=MPC, dt=DT,
                                     cbf_constraint=1.0, h=0.4, collided=False, weights=WEIGHTS)
    kwargs.update(overrides)
    return compute_reward(**kwargs)  # type: ignore[arg-type]


def test_reward_hand_computed_safe_step() -> None:
    reward, terms = _reward()
    # 5*1 + 12*0.5 - 0.1*0.04 - 0 - 0
    assert reward == pytest.approx(10.996)
    assert terms["b"] == 0.0 and terms["psi"] == 0.0
    assert sum(v for k, v in terms.items() if k.startswith("r_")) == pytest.approx(reward)


def test_reward_violating_constraint_is_lower_than_satisfying_it() -> None:
    satisfied, _ = _reward(cbf_constraint=3.0)
    violated, terms = _reward(cbf_constraint=-0.5)
    assert violated == pytest.approx(satisfied - 10.0 * 0.5)
    assert terms["r_psi"] == pytest.approx(-5.0)


def test_reward_bound_and_collision_terms() -> None:
    reward, terms = _reward(alpha_dot=0.3, alpha_unclipped=0.53)
    assert terms["r_b"] == pytest.approx(-20.0)
    assert reward == pytest.approx(5.0 + 6.0 - 0.1 * 0.09 - 20.0)
    crashed, terms = _reward(collided=True, d_o=0.1, h=-0.1, cbf_constraint=-0.2)
    # the d_o term is replaced by -100; rho, alpha_dot and psi terms still count
    assert terms["r_d"] == -100.0
    assert crashed == pytest.approx(-100.0 + 6.0 - 0.004 - 10.0 * 0.3)


def test_capped_distance_term_never_pays_for_standing_still() -> None:
    capped = dataclasses.replace(WEIGHTS, d_o_cap=0.5)
    assert distance_term(2.0, capped) == 0.0  # in the open: nothing for merely existing
    assert distance_term(0.5, capped) == 0.0
    assert distance_term(0.3, capped) == pytest.approx(5.0 * (0.3 - 0.5))  # the paper's slope near obstacles
    assert distance_term(0.3, WEIGHTS) == pytest.approx(1.5)  # the paper's form, uncapped and positive
    # same slope below the cap: the gradient the paper gives d_o survives the shift
    assert distance_term(0.4, capped) - distance_term(0.2, capped) == pytest.approx(
        distance_term(0.4, WEIGHTS) - distance_term(0.2, WEIGHTS))


@settings(max_examples=200, deadline=None)
@given(d_o=st.floats(0.0, 5.0), rho=st.floats(-1.0, 1.0))
def test_capped_reward_at_rest_in_the_open_is_not_positive(d_o: float, rho: float) -> None:
    """At rest (progress 0) with the condition met, the capped reward is <= 0 whatever d_o: an endless stall
    cannot out-earn a run to the goal, which the paper's +mu_d d_o per step let it (issue 13)."""
    capped = dataclasses.replace(WEIGHTS, d_o_cap=0.5)
    reward, _ = _reward(d_o=d_o, rho=0.0, alpha_dot=0.0, cbf_constraint=1.0, weights=capped)
    assert reward <= 1e-12
    moving, _ = _reward(d_o=d_o, rho=abs(rho), alpha_dot=0.0, cbf_constraint=1.0, weights=capped)
    assert moving >= reward


def test_discounted_return_hand_computed() -> None:
    assert discounted_return([1.0, 1.0, 1.0], 0.5) == pytest.approx(1.75)
    assert discounted_return([], 0.99) == 0.0
    assert discounted_return([0.0, 0.0, -100.0], 0.9) == pytest.approx(-81.0)
