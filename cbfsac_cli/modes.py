"""The names every layer shares: controllers, ZCBF modes, outcomes, and the field lists of the state and trace.

One home, so that a new controller or mode is one line here and the CLI's choices, the store's checks and the
report's tables follow. Pure: no imports beyond the standard library.
"""

from __future__ import annotations

from enum import StrEnum


class ControllerName(StrEnum):
    """The low-level controller: tracking MPC (VI-A), PD + ZCBF-QP (VI-B), or the DWA baseline (no ZCBF)."""

    mpc = "mpc"
    pd = "pd"
    dwa = "dwa"


class CbfMode(StrEnum):
    """How alpha is chosen: no ZCBF, one constant, the hand schedule, or the SAC policy."""

    none = "none"
    const = "const"
    schedule = "schedule"
    sac = "sac"


class Outcome(StrEnum):
    """How an episode ends: goal reached, contact with an obstacle, or the time limit."""

    success = "success"
    collision = "collision"
    timeout = "timeout"


CONTROLLERS: tuple[str, ...] = tuple(c.value for c in ControllerName)
#: The controllers that carry a ZCBF (and so an alpha to adapt); the DWA baseline has none. Decided here only:
#: everything else asks has_zcbf.
ZCBF_CONTROLLERS: tuple[str, ...] = (ControllerName.mpc.value, ControllerName.pd.value)


def has_zcbf(controller: str) -> bool:
    """Whether a ZCBF filters `controller` (a name or ControllerName), so that it has an alpha to set."""
    return str(controller) in ZCBF_CONTROLLERS
CBF_MODES: tuple[str, ...] = tuple(m.value for m in CbfMode)
OUTCOMES: tuple[str, ...] = tuple(o.value for o in Outcome)
#: Outcomes that end an episode as a terminal state (d_t = 1); a timeout is a truncation.
TERMINAL_OUTCOMES: tuple[str, ...] = (Outcome.success.value, Outcome.collision.value)

#: How a table, a progress bar or a summary names each ZCBF mode after its controller ("MPC const alpha").
CBF_MODE_LABELS: dict[str, str] = {
    CbfMode.none.value: "no ZCBF", CbfMode.const.value: "const alpha", CbfMode.schedule.value: "schedule",
    CbfMode.sac.value: "SAC",
}


def row_label(controller: str, cbf_mode: str, robot: str | None = None) -> str:
    """Display name of a (controller, ZCBF mode) row: "DWA" (it has no ZCBF to name), "MPC SAC", "PD const
    alpha"; with `robot`, "MPC SAC (spot)". A mode not in CBF_MODE_LABELS is shown as it is."""
    if controller == ControllerName.dwa:
        name = "DWA"
    else:
        name = f"{controller.upper()} {CBF_MODE_LABELS.get(cbf_mode, cbf_mode)}"
    return name if robot is None else f"{name} ({robot})"


#: The paper's state s_t = [theta v a omega d_o gamma_d rho alpha h] (Sec. V-C), in this order everywhere.
STATE_FIELDS: tuple[str, ...] = ("theta", "v", "a", "omega", "d_o", "gamma_d", "rho", "alpha", "h")
STATE_DIM: int = len(STATE_FIELDS)
#: Column names of s_{t+1} in the store's transitions.
NEXT_STATE_FIELDS: tuple[str, ...] = tuple(f"next_{name}" for name in STATE_FIELDS)
#: Order of the arrays in a transitions tuple zeta_k = (s, a, r, s_next, done, truncated).
TRANSITION_PARTS: tuple[str, ...] = ("s", "a", "r", "s_next", "done", "truncated")

#: Trace channels the episode loop keeps per control cycle: t [s], the TRUE x y [m], theta [rad], v [m/s],
#: omega [rad/s]; the pose estimate the controllers acted on x_est y_est [m], theta_est [rad], v_est [m/s];
#: alpha [1/s], h [m], d_o [m], rho [-], a_nom [m/s^2], omega_nom [rad/s], a_cmd [m/s^2], omega_cmd [rad/s],
#: clearance [m], intervened [0/1], solve_ms [ms]. The store accepts any 1-D arrays beside them.
TRACE_FIELDS: tuple[str, ...] = (
    "t", "x", "y", "theta", "v", "omega", "x_est", "y_est", "theta_est", "v_est", "alpha", "h", "d_o", "rho", "a_nom",
    "omega_nom", "a_cmd", "omega_cmd", "clearance", "intervened", "solve_ms",
)
