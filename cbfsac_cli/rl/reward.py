"""The transition reward of the paper (Sec. V-C), and the terms the shipped default adds:

    R = mu_d d_o + mu_rho rho - mu_r alpha_dot^2 - mu_b b(alpha) - mu_h psi(h)   [+ goal - time_cost]

Choices the paper leaves open (documented here, tested in tests/unit/test_rl_alpha_reward.py):

* Collision: the paper says the d_o term "imposes a large negative reward in the event of a collision", so on
  a collision the (level) d_o term is REPLACED by `collision_reward` (reward.collision: -1000 shipped, the paper
  gives no number; the shaped term is kept, closing its sum); the other terms still apply.
* b(alpha): the amount by which the unclipped update alpha_k + alpha_dot_k dt leaves [alpha_min, alpha_max],
  divided by the largest step the action allows, max|alpha_dot| dt. So b is 0 inside the bounds and at most 1
  for any admissible action, whatever the controller's alpha unit (MPC and PD share mu_b).
* psi(h): penalises VIOLATION of eq:cbf_const, c = L_f h + L_g h u + alpha h >= 0 (evaluated with the alpha in
  force, at the input reward.psi_input names), and leaving the safe set h < 0:
      psi = max(0, -c) + max(0, -h)
  It is zero while the constraint holds (the reference code penalised satisfaction: a sign slip). Which input c
  is read at is the caller's (reward.psi_input): shipped, the applied one ("applied", the paper's), which the
  filter makes meet c >= 0, so psi charges leaving C and the certificate's misses; or the one the controller
  wanted before filtering (u_Lambda, "wanted"), which charges how far alpha holds back the tracker: the goal
  and the time cost price that now, and it made clean successes return less than collisions
  (docs/reward-and-state.md).
* d_o term (reward.d_o_form): "level", mu_d d_o as the paper writes it (d_o_cap = 0), or mu_d (min(d_o,
  d_o_cap) - d_o_cap) <= 0; or "shaped", mu_d (gamma d_o' - d_o) over the step from d_o to d_o' (d_o' = 0 when
  the step ends the episode: a collision or the goal), a potential-based shaping (Ng, Harada and Russell,
  ICML 1999): its discounted sum over an episode is gamma^T d_o(T) mu_d - mu_d d_o(0) whatever the path, so
  it rewards opening the distance and charges closing it, but pays nothing for time spent far from obstacles
  (the level form pays +5 d_o every step: a robot 2 m clear earns more at 0.5 m/s than at 2 m/s).
* Arriving, soon: reward.goal on the step that reaches the goal, and reward.time_cost charged every step; with
  the shaped d_o term they rank the outcomes success-fast > success-slow > timeout > collision
  (docs/reward-and-state.md states the returns; tests/unit/test_rl_alpha_reward.py checks them).
* Manoeuvre cycles: where a deadlock manoeuvre, not alpha, chose the applied input (ControlStep.manoeuvre),
  psi's condition term is not charged (alpha did not choose what the condition is read at); its h < 0 term is:
  that is where the state is.
"""

from __future__ import annotations

from dataclasses import dataclass

from cbfsac_cli.rl.alpha_update import AlphaBounds


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the reward terms (paper values: mu_d 5, mu_rho 12, mu_r 0.1, mu_b 20, mu_h 10).

    mu_d: per metre of d_o [1/m]; mu_rho: per unit progress [-]; mu_r: per (alpha_dot)^2 [s^2/unit^2];
    mu_b: per unit of b [-]; mu_h: per unit of psi [1/(m/s)]; collision_reward: the d_o term on collision [-];
    d_o_form: "level" (mu_d d_o, capped by d_o_cap) or "shaped" (mu_d (gamma d_o' - d_o)); d_o_cap: distance [m]
    beyond which the level form earns nothing more, the term shifted to be <= 0 (0: the paper's mu_d d_o);
    gamma: the discount the shaped form uses, the SAC's [-]; goal_reward: on the step reaching the goal [-];
    time_cost: charged every step [-].
    """

    mu_d: float
    mu_rho: float
    mu_r: float
    mu_b: float
    mu_h: float
    collision_reward: float
    d_o_form: str
    d_o_cap: float
    gamma: float
    goal_reward: float
    time_cost: float


def distance_term(d_o: float, weights: RewardWeights, d_o_before: float = 0.0, ends: bool = False) -> float:
    """The d_o term [-] off collision for the step from d_o_before to d_o [m]: level, mu_d d_o, or mu_d (min(d_o,
    cap) - cap) with a cap; shaped, mu_d (gamma d_o - d_o_before), with d_o = 0 on a step that `ends` the episode."""
    if weights.d_o_form == "shaped":
        return weights.mu_d * (weights.gamma * (0.0 if ends else d_o) - d_o_before)
    if weights.d_o_cap > 0.0:
        return weights.mu_d * (min(d_o, weights.d_o_cap) - weights.d_o_cap)
    return weights.mu_d * d_o


def discounted_return(rewards: list[float], gamma: float) -> float:
    """sum_k gamma^k r_k [-] over one episode's rewards (a timeout's tail not bootstrapped)."""
    total = 0.0
    for r in reversed(rewards):
        total = r + gamma * total
    return total


def bound_violation(alpha_unclipped: float, bounds: AlphaBounds, dt: float) -> float:
    """b(alpha) [-]: overshoot of the unclipped update past the alpha bounds, in units of a full-rate step."""
    max_step = max(abs(bounds.alpha_dot_min), abs(bounds.alpha_dot_max)) * dt
    overshoot = max(0.0, alpha_unclipped - bounds.alpha_max) + max(0.0, bounds.alpha_min - alpha_unclipped)
    return overshoot / max_step


def cbf_violation(cbf_constraint: float, h: float, manoeuvre: bool = False) -> float:
    """psi(h) [m/s, m]: violation of eq:cbf_const (c < 0) plus how far outside C the state is (h < 0); on a
    manoeuvre's cycle the h term alone (alpha did not choose the input c is read at)."""
    return (0.0 if manoeuvre else max(0.0, -cbf_constraint)) + max(0.0, -h)


def compute_reward(
    *,
    d_o: float,
    rho: float,
    alpha_dot: float,
    alpha_unclipped: float,
    bounds: AlphaBounds,
    dt: float,
    cbf_constraint: float,
    h: float,
    collided: bool,
    weights: RewardWeights,
    d_o_before: float,
    arrived: bool,
    manoeuvre: bool = False,
) -> tuple[float, dict[str, float]]:
    """Reward r_t and its signed terms (which sum to r_t) plus the raw b and psi, for logging.

    d_o [m] after the step, d_o_before [m] before it, rho [-], alpha_dot [unit/s] (physical, after rescaling),
    alpha_unclipped [unit], dt [s], cbf_constraint = L_f h + L_g h u + alpha h [m/s], h [m], collided: the robot
    touched an obstacle; arrived: the step reached the goal; manoeuvre: a deadlock manoeuvre chose the input.
    """
    b = bound_violation(alpha_unclipped, bounds, dt)
    psi = cbf_violation(cbf_constraint, h, manoeuvre)
    # A collision replaces the level term; the shaped one still closes its sum (d_o' = 0: the episode ends).
    r_d = distance_term(d_o, weights, d_o_before, ends=collided or arrived)
    if collided:
        r_d = weights.collision_reward + (r_d if weights.d_o_form == "shaped" else 0.0)
    terms = {
        "r_d": r_d,
        "r_rho": weights.mu_rho * rho,
        "r_alpha_dot": -weights.mu_r * alpha_dot**2,
        "r_b": -weights.mu_b * b,
        "r_psi": -weights.mu_h * psi,
        "r_goal": weights.goal_reward if arrived else 0.0,
        "r_time": -weights.time_cost,
    }
    reward = float(sum(terms.values()))
    return reward, {**terms, "b": b, "psi": psi}
