"""alpha update (rl/alpha_update.py) and reward (rl/reward.py) on hand-computed cases."""

from __future__ import annotations

import dataclasses
from pathlib import Path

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
#: The paper's weights and forms (the level d_o term, no goal, no time cost).
WEIGHTS = RewardWeights(mu_d=5.0, mu_rho=12.0, mu_r=0.1, mu_b=20.0, mu_h=10.0, collision_reward=-100.0,
                        d_o_form="level", d_o_cap=0.0, gamma=0.99, goal_reward=0.0, time_cost=0.0)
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
                                     cbf_constraint=1.0, h=0.4, collided=False, weights=WEIGHTS, d_o_before=1.0,
                                     arrived=False)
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


# ------------------------------------------------------------------ the returns each reward gives each outcome
ROUTE_M, V_MAX, CLEAR_M = 11.0, 2.0, 2.0  # a BARN-like route, the Jackal's top speed, 2 m from any obstacle


def _run_return(weights: RewardWeights, speed: float, steps: int, ending: str) -> float:
    """Discounted return (gamma 0.99) of `steps` cycles at constant `speed` [m/s] along the route, CLEAR_M from
    obstacles, alpha steady: ending "goal" (the last step arrives), "collision" (the last step collides, from
    0.3 m) or "timeout" (the steps simply stop; a stall's bootstrap would add < 1e-4 of a step's reward)."""
    rewards = []
    for k in range(steps):
        last = k == steps - 1
        collided = last and ending == "collision"
        r, _ = compute_reward(d_o=0.0 if collided else CLEAR_M, rho=speed / V_MAX, alpha_dot=0.0, alpha_unclipped=0.3,
                              bounds=MPC, dt=DT, cbf_constraint=0.5, h=1.0, collided=collided, weights=weights,
                              d_o_before=0.3 if collided else CLEAR_M, arrived=last and ending == "goal")
        rewards.append(r)
    return discounted_return(rewards, 0.99)


def _outcomes(weights: RewardWeights) -> dict[str, float]:
    cycles = lambda v: round(ROUTE_M / (v * DT))  # noqa: E731 - cycles to cover the route at v
    returns = {"success at 2 m/s": _run_return(weights, 2.0, cycles(2.0), "goal"),
               "success at 0.5 m/s": _run_return(weights, 0.5, cycles(0.5), "goal"),
               "timeout, standing": _run_return(weights, 0.0, 1000, "timeout"),
               "timeout, crawling at 0.1 m/s": _run_return(weights, 0.1, 1000, "timeout")}
    for fraction in (0.1, 0.5, 0.98):  # collisions early, halfway and just short of the goal, at 2 m/s
        returns[f"collision at {fraction:.0%} of the route"] = _run_return(
            weights, 2.0, max(1, round(fraction * cycles(2.0))), "collision")
    return returns


def test_the_shipped_reward_ranks_fast_success_then_slow_success_then_timeout_then_collision() -> None:
    from cbfsac_cli.config import load_config
    from cbfsac_cli.runtime import params

    r = _outcomes(params.reward_weights(load_config()))
    assert r["success at 2 m/s"] > r["success at 0.5 m/s"]
    worst_timeout = min(r["timeout, standing"], r["timeout, crawling at 0.1 m/s"])
    best_timeout = max(r["timeout, standing"], r["timeout, crawling at 0.1 m/s"])
    assert r["success at 0.5 m/s"] > best_timeout
    assert worst_timeout > max(v for k, v in r.items() if k.startswith("collision"))


def test_the_papers_reward_pays_more_for_arriving_slowly_and_for_standing_still() -> None:
    """What the shaped term, the goal and the time cost are for (issue 34's calculation: 1,158 against 934)."""
    from cbfsac_cli.config import load_config
    from cbfsac_cli.runtime import params

    r = _outcomes(params.reward_weights(load_config([Path("paper")])))
    assert r["success at 0.5 m/s"] == pytest.approx(1158.4, abs=1.0)
    assert r["success at 2 m/s"] == pytest.approx(934.2, abs=1.0)
    assert r["timeout, standing"] > r["success at 2 m/s"]  # 2 m clear for 100 s out-earns arriving fast


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), steps=st.integers(1, 60), ends=st.booleans())
def test_the_shaped_distance_term_sums_to_the_same_whatever_the_path(seed: int, steps: int, ends: bool) -> None:
    """sum gamma^k mu_d (gamma d_k+1 - d_k) = gamma^T mu_d d_T - mu_d d_0, with d_T = 0 where the episode ends."""
    shaped = dataclasses.replace(WEIGHTS, d_o_form="shaped")
    d = np.random.default_rng(seed).uniform(0.0, 2.0, steps + 1)
    terms = [distance_term(d[k + 1], shaped, d[k], ends=ends and k == steps - 1) for k in range(steps)]
    end = 0.0 if ends else 0.99**steps * d[-1]
    assert discounted_return(terms, 0.99) == pytest.approx(5.0 * (end - d[0]), abs=1e-9)


def test_a_manoeuvre_cycle_is_not_charged_the_condition_it_did_not_choose() -> None:
    assert cbf_violation(cbf_constraint=-0.4, h=0.5, manoeuvre=True) == 0.0
    assert cbf_violation(cbf_constraint=-0.4, h=-0.2, manoeuvre=True) == pytest.approx(0.2)  # outside C still counts
    _, charged = _reward(cbf_constraint=-0.4)
    _, spared = _reward(cbf_constraint=-0.4, manoeuvre=True)
    assert charged["r_psi"] == pytest.approx(-4.0) and spared["r_psi"] == 0.0


def test_the_goal_and_the_time_cost_are_their_own_terms() -> None:
    weights = dataclasses.replace(WEIGHTS, goal_reward=500.0, time_cost=1.0)
    reward, terms = _reward(weights=weights, arrived=True)
    assert terms["r_goal"] == 500.0 and terms["r_time"] == -1.0
    assert reward == pytest.approx(sum(v for k, v in terms.items() if k.startswith("r_")))
    _, passing = _reward(weights=weights)
    assert passing["r_goal"] == 0.0 and passing["r_time"] == -1.0
