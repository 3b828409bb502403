"""The low-level controllers Lambda behind one interface for the episode loop: PD + ZCBF-QP, MPC, DWA.

Each adapter answers two questions per control cycle:
  nominal(...) -> u_Lambda, the controller's desired input (the `a`, `omega` of the SAC state s_t);
  act(...)     -> the input sent to the robot and what the safety layer did (ControlStep).
"""

from __future__ import annotations

import dataclasses
import time
from collections import deque
from dataclasses import dataclass

import numpy as np

from cbfsac_cli.control import pd as pd_mod
from cbfsac_cli.control.barrier import Barrier
from cbfsac_cli.control.interface import Controller, ControlStep, Perception
from cbfsac_cli.control.mpc import MPCParams, TrackingMPC
from cbfsac_cli.control.mpc_reference import sample_reference
from cbfsac_cli.control.one_step import OneStepCertificate
from cbfsac_cli.control.qp_filter import FilterParams, QPFilter, tightened_bounds
from cbfsac_cli.control.unicycle import InputBounds, clip_input
from cbfsac_cli.control.unstick import H_TOLERANCE, Manoeuvre, UnstickParams, choose, creep, route_target
from cbfsac_cli.control.zcbf import ZcbfRow
from cbfsac_cli.modes import ControllerName

#: [m/s]: a recovery input whose ZCBF condition value is above minus this meets it (round-off of the Lie terms).
_CONSTRAINT_TOL = 1e-9


def wanted_constraint(certificate: OneStepCertificate, p: Perception, u_wanted: np.ndarray, alpha: float,
                      box: InputBounds) -> float:
    """The one-step condition (h(x_k+1) - target) / dt [m/s] at u_wanted clipped to the box, on the model."""
    u = clip_input(u_wanted, box)
    target = certificate.target(p.h, alpha, float(p.x[3]))
    return (float(certificate.h_after(p.x, u, p.field)) - target) / certificate.dt


@dataclass(frozen=True)
class PDSetup:
    """What the PD + ZCBF-QP needs: gains, input bounds, the filter, the barrier, the control period dt [s] and
    the condition's form (pd.barrier_form: "discrete", the one-step row, or "continuous", the paper's)."""

    gains: pd_mod.PDGains
    bounds: InputBounds
    filter: FilterParams
    barrier: Barrier
    dt: float
    barrier_form: str


class PDController:
    """PD tracking (paper VI-B) filtered by a ZCBF-QP when alpha is given: the one-step (discrete) row
    h(x_k+1) >= (1 - alpha dt) h(x_k) by default, eq:cbf_qp's continuous row with pd.barrier_form = continuous."""

    name = ControllerName.pd.value

    def __init__(self, setup: PDSetup) -> None:
        self.gains, self.bounds, self.barrier, self.dt = setup.gains, setup.bounds, setup.barrier, setup.dt
        self.filter = QPFilter(setup.filter)
        # The one-step row everywhere, inside C and out, for the forms whose half-plane keeps its meaning below
        # h = 0 (control.qp_filter): no separate recovery, whose centre-distance rule let the robot accelerate
        # along an obstacle its corners were touching (traced PD collisions). The paper's form keeps both.
        self.one_step = setup.barrier_form == "discrete" and self.barrier.meaningful_below_zero
        self.certificate = OneStepCertificate(self.barrier, self.filter, self.dt)

    def reset(self) -> None:
        pass

    def nominal(self, p: Perception) -> np.ndarray:
        ref = pd_mod.reference_point(p.traj, p.t)
        return pd_mod.pd_control(p.x, ref, self.gains, self.bounds)

    def act(self, p: Perception, u_nominal: np.ndarray, alpha: float | None) -> ControlStep:
        if alpha is None:
            return ControlStep(u=u_nominal)
        box = tightened_bounds(self.bounds, float(p.x[3]), self.dt)
        start = time.perf_counter()
        if self.one_step:
            u, info = self.certificate.certify(p.x, p.h, p.field, u_nominal, alpha, box)
            solve_ms = (time.perf_counter() - start) * 1e3
            return ControlStep(u=u, intervened=info.intervened, infeasible=info.infeasible, solve_ms=solve_ms,
                               cbf_constraint=info.constraint,
                               cbf_constraint_wanted=wanted_constraint(self.certificate, p, u_nominal, alpha, box))
        if self.barrier.outside(p.d_o):
            # The centre inside the barrier's radius: move only so as to get back out. Infeasible only where that
            # input misses the condition (a robot at rest there meets "h must not fall" by standing still).
            u = self.barrier.recovery_input(u_nominal, p.x, p.grad, box.a_min, box.a_max, box.omega_max)
            row = self._row(p, alpha)
            constraint = row.value(u)
            return ControlStep(u=u, intervened=True, infeasible=constraint < -_CONSTRAINT_TOL,
                               solve_ms=(time.perf_counter() - start) * 1e3, cbf_constraint=constraint,
                               cbf_constraint_wanted=row.value(clip_input(u_nominal, box)))
        row = self._row(p, alpha)
        u, info = self.filter.certify(u_nominal, row, box)
        solve_ms = (time.perf_counter() - start) * 1e3
        return ControlStep(u=u, intervened=info.intervened, infeasible=info.infeasible, solve_ms=solve_ms,
                           cbf_constraint=info.constraint, cbf_constraint_wanted=row.value(clip_input(u_nominal, box)))

    def _row(self, p: Perception, alpha: float) -> ZcbfRow:
        """eq:cbf_qp's row at the perceived state, with the extended class-K slope at this h."""
        return ZcbfRow.continuous(p.lf, p.lg, p.h, float(self.barrier.rate(p.h, alpha, float(p.x[3]))))


@dataclass(frozen=True)
class MPCSetup:
    """What the tracking MPC needs: its parameters (horizon, weights, bounds, barrier), the ESDF distance [m]
    beyond which it writes no barrier rows, whether its first input is certified on the one-step row (with
    `filter`), and the control period control_dt [s]."""

    mpc: MPCParams
    barrier_cutoff: float
    certify_first_input: bool
    filter: FilterParams
    control_dt: float


class MPCController:
    """Tracking MPC with the ZCBF at every stage (paper VI-A); alpha None solves without the barrier.

    u_Lambda (the state's desired input) is the input the previous cycle's plan holds for now, or the
    reference feed-forward at the first cycle: the MPC's intent before this cycle's alpha is applied.
    """

    name = ControllerName.mpc.value

    def __init__(self, setup: MPCSetup) -> None:
        self.params = setup.mpc
        self.mpc = TrackingMPC(self.params, barrier_cutoff=setup.barrier_cutoff)
        self._next_input: np.ndarray | None = None
        # The plan's rows are tangents of h at the previous plan (at most sqp_iterations of them): of the 73
        # steps that left h more than 0.05 m below its one-step target in the last 2.5 s before the 22
        # collisions at alpha 1 (test worlds x 3 trials), 63 came from a first input that met its tangent row
        # but missed the condition on the model. The first input is certified like the PD's.
        barrier = self.params.barrier
        certified = setup.certify_first_input and self.params.barrier_form == "discrete"
        self.certificate = (OneStepCertificate(barrier, QPFilter(setup.filter), setup.control_dt)
                            if certified and barrier.meaningful_below_zero else None)

    def reset(self) -> None:
        self.mpc.reset()
        self._next_input = None

    def nominal(self, p: Perception) -> np.ndarray:
        if self._next_input is not None:
            return self._next_input.copy()
        ref = pd_mod.reference_point(p.traj, p.t)
        return np.array([ref.a, ref.omega])

    def act(self, p: Perception, u_nominal: np.ndarray, alpha: float | None) -> ControlStep:
        ref = sample_reference(p.traj, p.t, self.params.dt, self.params.horizon)
        u, info = self.mpc.solve(p.x, ref, p.field, alpha, clock=time.perf_counter)
        barrier = self.params.barrier
        if alpha is not None and barrier.outside(p.d_o):
            # The centre within the barrier's radius (r_v + sensing margin) of an obstacle: a turn sweeps the
            # footprint's corners into it whatever h says
            # (traced: the low-alpha collisions), so keep only the motion that opens the distance, as the PD does.
            b = self.params.bounds
            u = barrier.recovery_input(u, p.x, p.grad, b.a_min, b.a_max, b.omega_max)
        self._next_input = info.inputs[1].copy() if info.inputs.shape[0] > 1 else None
        solve_ms = float(info.solve_time_ms or float("nan"))
        fallback = info.status != "ok"
        if alpha is not None and self.certificate is not None:
            start = time.perf_counter()
            box = tightened_bounds(self.params.bounds, float(p.x[3]), self.certificate.dt)
            u, cert = self.certificate.certify(p.x, p.h, p.field, u, alpha, box)
            return ControlStep(u=u, intervened=cert.intervened, infeasible=cert.infeasible, fallback=fallback,
                               solve_ms=solve_ms + (time.perf_counter() - start) * 1e3,
                               cbf_constraint=cert.constraint,
                               cbf_constraint_wanted=wanted_constraint(self.certificate, p, u_nominal, alpha, box))
        constraint = -info.slack_now if alpha is not None else float("nan")
        # infeasible: the applied input's barrier row needed slack (a later stage's slack is a forecast the next
        # cycles replan against, not a violation of what is sent to the robot)
        return ControlStep(u=u, intervened=False, infeasible=info.violated_now, fallback=fallback,
                           solve_ms=solve_ms, cbf_constraint=constraint)


#: [m]: spacing of the trail points the retrace backs along.
TRAIL_SPACING = 0.02
#: [-]: the trail kept, in multiples of unstick.retrace_m: enough for a few retraces one after the other.
TRAIL_KEPT = 4.0


@dataclass(frozen=True)
class UnstickSetup:
    """The deadlock manoeuvre's parameters, the barrier it keeps, the input bounds and the control period [s]."""

    unstick: UnstickParams
    barrier: Barrier
    bounds: InputBounds
    dt: float


class UnstickWrapper:
    """A tracker (MPC or PD) with the way out of a deadlock at rest on the ZCBF's boundary (control.unstick).

    Once the barrier has held the robot at rest for unstick.after_s while u_Lambda asks it to move (wedged), the
    manoeuvre `choose` finds is driven; once it has stood still for twice that for any reason (stalled: the MPC's
    own rows holding its plan at rest, or turning it in place back and forth; unstick.creep), the `creep`
    forward (or, where that advances too little, what `choose` finds). Either is driven one command per cycle,
    each checked on the prediction model against the floor min(h, 0) (a step that would go below it ends the
    manoeuvre). The robot's trail (where the tracker drove it forward, the last TRAIL_KEPT x unstick.retrace_m)
    is kept through every manoeuvre for the retrace, which backs along it from its point nearest the robot. The
    tracker still runs every cycle (its warm start and u_Lambda stay current; its input is what the episode
    records as wanted) and is reset when the manoeuvre ends. Only a manoeuvre's steps may reverse (ControlStep.v_floor).
    """

    def __init__(self, inner: Controller, setup: UnstickSetup) -> None:
        self.inner, self.name = inner, inner.name
        self.params, self.barrier, self.bounds, self.dt = setup.unstick, setup.barrier, setup.bounds, setup.dt
        self.manoeuvres = 0
        self.creeps = 0
        self.retraces = 0
        self._held = 0
        self._still = 0
        self._plan: np.ndarray | None = None
        self._k = 0
        self._trail: deque[np.ndarray] = self._empty_trail()

    def reset(self) -> None:
        self.inner.reset()
        self.manoeuvres, self.creeps, self.retraces, self._held, self._still = 0, 0, 0, 0, 0
        self._plan, self._k, self._trail = None, 0, self._empty_trail()

    def nominal(self, p: Perception) -> np.ndarray:
        return self.inner.nominal(p)

    def diagnostics(self) -> dict[str, object]:
        """The episode's count of manoeuvres (of which creeps out of a stall, and retraces)."""
        return {"unstick_manoeuvres": self.manoeuvres, "unstick_creeps": self.creeps, "unstick_retraces": self.retraces}

    def act(self, p: Perception, u_nominal: np.ndarray, alpha: float | None) -> ControlStep:
        step = self.inner.act(p, u_nominal, alpha)
        if alpha is None:
            return step
        if self._plan is None:
            self._extend_trail(p.x)
        deadlock = self._deadlock(p, u_nominal, step) if self._plan is None else None
        if deadlock is not None:
            plan = self._way_out(p, deadlock)
            if plan is not None:
                self._plan, self._k, self._still = plan.commands, 0, 0
                self.manoeuvres += 1
                self.retraces += plan.retraced > 0.0
        if self._plan is not None:
            manoeuvre = self._manoeuvre_step(p, step)
            if manoeuvre is not None:
                return manoeuvre
        return step

    def _way_out(self, p: Perception, deadlock: str) -> Manoeuvre | None:
        """Wedged: the best-aligned manoeuvre (`choose`, the retrace among them); stalled: the creep forward, else
        the same as wedged."""
        target = route_target(p.traj.positions, p.x[:2], self.params.lookahead)
        trail = np.array(self._trail) if self._trail else None

        def h_of(states: np.ndarray) -> np.ndarray:
            return self.barrier.linearise(states, p.field)[0]

        if deadlock == "stalled":
            plan = creep(p.x, p.h, target, h_of, self.params, self.dt)
            if plan is not None:
                self.creeps += 1
                return plan
        return choose(p.x, p.h, target, h_of, self.params, self.dt, trail)

    def _empty_trail(self) -> deque[np.ndarray]:
        """The trail's points, TRAIL_SPACING apart: the last TRAIL_KEPT x retrace_m [m] of them."""
        return deque(maxlen=max(2, int(TRAIL_KEPT * self.params.retrace_m / TRAIL_SPACING)))

    def _extend_trail(self, x: np.ndarray) -> None:
        """Keep where the tracker drives forward."""
        if float(x[3]) <= self.params.rest_speed:
            return
        xy = np.asarray(x[:2], dtype=float).copy()
        if not self._trail or np.hypot(*(xy - self._trail[-1])) >= TRAIL_SPACING:
            self._trail.append(xy)

    def _deadlock(self, p: Perception, u_nominal: np.ndarray, step: ControlStep) -> str | None:
        """"wedged" once the barrier has held the robot at rest for after_s while u_Lambda asks it to move (the PD's
        filter or the MPC's own rows, which its certificate then need not correct); with unstick.creep "stalled"
        once it has stood still for twice that, for any reason (its own plan at rest, turning in place back and
        forth, or wedged with no manoeuvre found); else None. Each count restarts when it fires."""
        at_rest = abs(float(p.x[3])) < self.params.rest_speed
        asks = u_nominal[0] > 0.5 or abs(float(u_nominal[1])) > 0.3
        self._held = self._held + 1 if at_rest and asks and not np.allclose(step.u, u_nominal, atol=0.1) else 0
        self._still = self._still + 1 if at_rest else 0
        if self._held * self.dt >= self.params.after_s:
            self._held = 0
            return "wedged"
        if self.params.creep and self._still * self.dt >= 2.0 * self.params.after_s:
            self._still = 0
            return "stalled"
        return None

    def _manoeuvre_step(self, p: Perception, step: ControlStep) -> ControlStep | None:
        """The manoeuvre's next command as [a, omega], or None (manoeuvre over) where it would lower h below the
        floor on the model."""
        v_cmd, omega = self._plan[self._k]
        self._k += 1
        b = self.bounds
        u = np.array([min(max((v_cmd - float(p.x[3])) / self.dt, b.a_min), b.a_max), omega])
        floor = min(p.h, 0.0)
        margin = float(self.barrier.h_after(p.x, u, p.field, self.dt)) - floor
        if self._k >= self._plan.shape[0] or margin < -H_TOLERANCE:
            self._plan = None
            self.inner.reset()  # the tracker's warm start belongs to the pose before the manoeuvre
            if margin < -H_TOLERANCE:
                return None
        return dataclasses.replace(step, u=u, intervened=True, infeasible=False, cbf_constraint=margin / self.dt,
                                   v_floor=-self.params.speed, manoeuvre=True)
