"""The transition reward of the paper (Sec. V-C):

    R = mu_d d_o + mu_rho rho - mu_r alpha_dot^2 - mu_b b(alpha) - mu_h psi(h)

Choices the paper leaves open (documented here, tested in tests/unit/test_rl_alpha_reward.py):

* Collision: the paper says the d_o term "imposes a large negative reward in the event of a collision", so on
  a collision the d_o term is REPLACED by `collision_reward` (-100); the other terms still apply.
* b(alpha): the amount by which the unclipped update alpha_k + alpha_dot_k dt leaves [alpha_min, alpha_max],
  divided by the largest step the action allows, max|alpha_dot| dt. So b is 0 inside the bounds and at most 1
  for any admissible action, whatever the controller's alpha unit (MPC and PD share mu_b).
* psi(h): penalises VIOLATION of eq:cbf_const, c = L_f h + L_g h u + alpha h >= 0 (evaluated with the input u
  actually applied and the alpha in force), and leaving the safe set h < 0:
      psi = max(0, -c) + max(0, -h)
  It is zero while the constraint holds (the reference code penalised satisfaction: a sign slip).
"""

from __future__ import annotations

from dataclasses import dataclass

from cbfsac_cli.rl.alpha_update import AlphaBounds


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the reward terms (paper values: mu_d 5, mu_rho 12, mu_r 0.1, mu_b 20, mu_h 10).

    mu_d: per metre of d_o [1/m]; mu_rho: per unit progress [-]; mu_r: per (alpha_dot)^2 [s^2/unit^2];
    mu_b: per unit of b [-]; mu_h: per unit of psi [1/(m/s)]; collision_reward: the d_o term on collision [-].
    """

    mu_d: float
    mu_rho: float
    mu_r: float
    mu_b: float
    mu_h: float
    collision_reward: float


def bound_violation(alpha_unclipped: float, bounds: AlphaBounds, dt: float) -> float:
    """b(alpha) [-]: overshoot of the unclipped update past the alpha bounds, in units of a full-rate step."""
    max_step = max(abs(bounds.alpha_dot_min), abs(bounds.alpha_dot_max)) * dt
    overshoot = max(0.0, alpha_unclipped - bounds.alpha_max) + max(0.0, bounds.alpha_min - alpha_unclipped)
    return overshoot / max_step


def cbf_violation(cbf_constraint: float, h: float) -> float:
    """psi(h) [m/s, m]: violation of eq:cbf_const (c < 0) plus how far outside C the state is (h < 0)."""
    return max(0.0, -cbf_constraint) + max(0.0, -h)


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
) -> tuple[float, dict[str, float]]:
    """Reward r_t and its signed terms (which sum to r_t) plus the raw b and psi, for logging.

    d_o [m], rho [-], alpha_dot [unit/s] (physical, after rescaling), alpha_unclipped [unit], dt [s],
    cbf_constraint = L_f h + L_g h u + alpha h [m/s], h [m], collided: the robot touched an obstacle.
    """
    b = bound_violation(alpha_unclipped, bounds, dt)
    psi = cbf_violation(cbf_constraint, h)
    terms = {
        "r_d": weights.collision_reward if collided else weights.mu_d * d_o,
        "r_rho": weights.mu_rho * rho,
        "r_alpha_dot": -weights.mu_r * alpha_dot**2,
        "r_b": -weights.mu_b * b,
        "r_psi": -weights.mu_h * psi,
    }
    reward = float(sum(terms.values()))
    return reward, {**terms, "b": b, "psi": psi}
