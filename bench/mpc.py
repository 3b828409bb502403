"""Benchmark of the tracking MPC + ZCBF (cbfsac_cli.control.mpc): solve time, SQP iterations, control-cycle time.

Closed loop on the ideal unicycle (RK4, no actuator lag) through an analytic field of discs, then a sweep of
barrier form x SQP iterations in front of a wall (a fixed count: no early stop), and the QP value-update vs.
rebuild cost. The episode cases run the configured SQP limit and early stop (configs/default.toml [mpc]).
Numbers on a shared machine are noisy: compare medians, not single runs. Prints a table, then exactly one JSON line.

    .venv/bin/python bench/mpc.py [--seconds 20] [--one-core]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time

import numpy as np

from cbfsac_cli.config import load_config
from cbfsac_cli.control.barrier import Barrier, BrakingBarrier, PaperBarrier, PointBarrier
from cbfsac_cli.control.mpc import MPCParams, TrackingMPC
from cbfsac_cli.control.mpc_qp import ClarabelQP
from cbfsac_cli.control.mpc_reference import sample_reference
from cbfsac_cli.control.one_step import OneStepCertificate
from cbfsac_cli.control.qp_filter import QPFilter, tightened_bounds
from cbfsac_cli.control.unicycle import InputBounds, predict_step, step
from cbfsac_cli.geometry.field import FieldSample
from cbfsac_cli.runtime import params as runtime_params

BOUNDS = InputBounds(a_min=-3.0, a_max=3.0, omega_max=1.8, v_min=0.0, v_max=2.0)
R_V, D1 = 0.333, 0.3
CFG = load_config()  # the headline case runs what `cbfsac eval --controller mpc` runs
SHIPPED = runtime_params.barrier(CFG)  # the configured barrier (zcbf.form), as the episode loop builds it
PAPER = PaperBarrier(R_V, D1)  # eq:h_func_def, the paper's form, for comparison
BRAKING = BrakingBarrier(SHIPPED.r_v, CFG.zcbf.a_brake, CFG.zcbf.reaction_time, CFG.zcbf.recovery_rate)
#: Row forms the configured barrier supports (the stopping form has no continuous rows).
FORMS = ("continuous", "discrete") if isinstance(SHIPPED, PointBarrier) else ("discrete",)


def make_params(form: str, iterations: int, step_tol: float = 0.0, barrier: Barrier = SHIPPED) -> MPCParams:
    """The values of configs/default.toml [mpc] / [robot], with `barrier` (default: the configured one)."""
    return MPCParams(
        horizon=15,
        dt=0.1,
        q=(10.0, 10.0, 1.0, 1.0, 20.0, 5.0),
        p=(0.5, 0.5),
        m=(20.0, 20.0, 2.0, 2.0, 40.0, 10.0),
        bounds=BOUNDS,
        barrier=barrier,
        barrier_form=form,  # type: ignore[arg-type]
        sqp_iterations=iterations,
        sqp_step_tol=step_tol,
        time_budget_ms=50.0,
        slack_weight=1.0e5,
    )


class Discs:
    """d_o to the nearest disc (exact gradient and Hessian)."""

    def __init__(self, centres: list[tuple[float, float]], radii: list[float]) -> None:
        self.centres, self.radii = np.array(centres, dtype=float), np.array(radii, dtype=float)

    def sample(self, x: float, y: float) -> FieldSample:
        best = min(range(len(self.radii)), key=lambda i: math.dist((x, y), self.centres[i]) - self.radii[i])
        dx, dy = x - self.centres[best, 0], y - self.centres[best, 1]
        norm = math.hypot(dx, dy)
        nx, ny = dx / norm, dy / norm
        hess = np.array([[1.0 - nx * nx, -nx * ny], [-nx * ny, 1.0 - ny * ny]]) / norm
        return FieldSample(norm - float(self.radii[best]), np.array([nx, ny]), hess)

    def samples(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Batched `sample` (the MPC's fast path, as the ESDF offers it): d (n,), grad (n, 2), hess (n, 2, 2)."""
        rel = xy[:, None, :] - self.centres[None]
        norms = np.linalg.norm(rel, axis=2)
        best = np.argmin(norms - self.radii[None], axis=1)
        rows = np.arange(xy.shape[0])
        norm = norms[rows, best]
        unit = rel[rows, best] / norm[:, None]
        hess = (np.eye(2)[None] - unit[:, :, None] * unit[:, None, :]) / norm[:, None, None]
        return norm - self.radii[best], unit, hess

    def distance(self, xy: np.ndarray) -> np.ndarray:
        norms = np.linalg.norm(xy[:, None, :] - self.centres[None], axis=2)
        return (norms - self.radii[None]).min(axis=1)


class Wall:
    """d_o = x_wall - x: a wall across the path."""

    def __init__(self, x_wall: float) -> None:
        self.x_wall = x_wall

    def sample(self, x: float, y: float) -> FieldSample:
        return FieldSample(self.x_wall - x, np.array([-1.0, 0.0]), np.zeros((2, 2)))

    def samples(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        n = xy.shape[0]
        return self.x_wall - xy[:, 0], np.tile([-1.0, 0.0], (n, 1)), np.zeros((n, 2, 2))

    def distance(self, xy: np.ndarray) -> np.ndarray:
        return self.x_wall - xy[:, 0]


class Line:
    """r(t) = (v t, 0)."""

    def __init__(self, v: float) -> None:
        self.v = v

    def position(self, t: float) -> np.ndarray:
        return np.array([self.v * t, 0.0])

    def velocity(self, t: float) -> np.ndarray:
        return np.array([self.v, 0.0])

    def acceleration(self, t: float) -> np.ndarray:
        return np.zeros(2)

    def theta_r(self, t: float) -> float:
        return 0.0

    def omega_r(self, t: float) -> float:
        return 0.0


class Wave:
    """r(t) = (v t, A sin(k v t)): a curved path that weaves between obstacles."""

    def __init__(self, v: float, amplitude: float, wavenumber: float) -> None:
        self.v, self.amp, self.k = v, amplitude, wavenumber

    def position(self, t: float) -> np.ndarray:
        s = self.v * t
        return np.array([s, self.amp * math.sin(self.k * s)])

    def velocity(self, t: float) -> np.ndarray:
        s = self.v * t
        return self.v * np.array([1.0, self.amp * self.k * math.cos(self.k * s)])

    def acceleration(self, t: float) -> np.ndarray:
        s = self.v * t
        return self.v**2 * np.array([0.0, -self.amp * self.k**2 * math.sin(self.k * s)])

    def theta_r(self, t: float) -> float:
        vel = self.velocity(t)
        return math.atan2(vel[1], vel[0])

    def omega_r(self, t: float) -> float:
        vel, acc = self.velocity(t), self.acceleration(t)
        return float((vel[0] * acc[1] - vel[1] * acc[0]) / (vel @ vel))


def episode(mpc: TrackingMPC, traj, field, alpha: float | None, seconds: float, x0: np.ndarray,
            certificate: OneStepCertificate | None = None) -> dict:
    """Closed loop on the ideal unicycle; per-cycle timings and safety/tracking figures. With `certificate`, the
    first input passes the one-step certificate as `cbfsac eval` does (mpc.certify_first_input), inside the cycle
    time."""
    x = x0.copy()
    solve_ms, cycle_ms, iters, err, clearance, mismatch = [], [], [], [], [], []
    violations, fallbacks, pred_unsafe, qp_iters, reasons, certified = 0, 0, 0, [], {}, 0
    dt = mpc.params.dt
    for i in range(round(seconds / dt)):
        t0 = time.perf_counter()
        ref = sample_reference(traj, i * dt, dt, mpc.params.horizon)
        u, info = mpc.solve(x, ref, field, alpha, clock=time.perf_counter)
        if certificate is not None and alpha is not None:
            h_now = float(SHIPPED.linearise(x[None], field)[0][0])
            box = tightened_bounds(BOUNDS, float(x[3]), dt)
            u, cert = certificate.certify(x, h_now, field, u, alpha, box)
            certified += int(cert.intervened)
        cycle_ms.append((time.perf_counter() - t0) * 1e3)
        solve_ms.append(info.solve_time_ms)
        iters.append(info.sqp_iterations)
        violations += int(info.violated)
        fallbacks += int(info.status != "ok")
        qp_iters.append(info.qp_iterations)
        if info.reason:
            reasons[info.reason] = reasons.get(info.reason, 0) + 1
        if field is not None:
            pred_unsafe += int(np.nanmin(info.h) < 0.0)
            clearance.append(float(field.distance(x[None, :2])[0] - R_V))
        sim = [info.states[0]]
        for uk in info.inputs:
            sim.append(predict_step(sim[-1], uk, dt))
        mismatch.append(float(np.max(np.abs(np.array(sim)[:, :2] - info.states[:, :2]))))
        err.append(float(np.linalg.norm(x[:2] - ref.position[0])))
        x = step(x, u, dt, "rk4")
    return {
        "solve_ms_median": float(np.median(solve_ms)),
        "solve_ms_p99": float(np.percentile(solve_ms, 99)),
        "cycle_ms_median": float(np.median(cycle_ms)),
        "cycle_ms_p99": float(np.percentile(cycle_ms, 99)),
        "sqp_iterations_mean": float(np.mean(iters)),
        "qp_iterations_mean": float(np.mean(qp_iters)),
        "fallback_reasons": reasons,
        "tracking_error_mean_m": float(np.mean(err)),
        "min_clearance_m": float(min(clearance)) if clearance else None,
        "final_x_m": float(x[0]),
        "violations": violations,
        "fallbacks": fallbacks,
        "predicted_h_negative_cycles": pred_unsafe,
        "linearisation_mismatch_max_m": float(np.max(mismatch)),
        "certificate_interventions": certified,
    }


def qp_update_vs_rebuild(repeats: int = 200) -> dict:
    """Median Clarabel time [ms] for one QP: value update on the fixed pattern vs. a new solver each time."""
    mpc = TrackingMPC(make_params(FORMS[0], 1))
    data = mpc.first_qp(np.array([2.0, 0.0, 0.1, 1.5]), sample_reference(Line(1.5), 1.3, 0.1, 15), Wall(5.0), 0.3)
    out = {}
    for name, rebuild in (("update", False), ("rebuild", True)):
        qp = ClarabelQP(15, rebuild=rebuild)
        qp.solve(data)
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            qp.solve(data)
            times.append((time.perf_counter() - t0) * 1e3)
        out[f"qp_{name}_ms_median"] = float(np.median(times))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="length of the main episode [s]")
    parser.add_argument("--one-core", action="store_true", help="pin this process to one CPU")
    args = parser.parse_args()
    if args.one_core and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    discs = Discs([(4.0, 0.9), (7.0, -0.9), (10.0, 0.9), (13.0, -0.9), (16.0, 0.0)], [0.3, 0.3, 0.3, 0.3, 0.25])
    results: dict = {}
    wave = Wave(v=1.2, amplitude=0.6, wavenumber=math.pi / 3.0)
    start = np.array([0.0, 0.0, 0.5, 1.2])
    cfg_mpc = CFG.mpc
    sqp, tol, alpha = cfg_mpc.sqp_iterations, cfg_mpc.sqp_step_tol, CFG.zcbf.mpc.alpha_const
    main_name = f"episode_discs_{cfg_mpc.barrier_form}_{SHIPPED.name}_sqp{sqp}_alpha{alpha:g}"
    for form in FORMS:
        for iterations in sorted({1, sqp}):
            mpc = TrackingMPC(make_params(form, iterations, tol))
            results[f"episode_discs_{form}_{SHIPPED.name}_sqp{iterations}_alpha{alpha:g}"] = episode(
                mpc, wave, discs, alpha, args.seconds, start)
    # the paper's form and bounds as they were shipped before the braking form (continuous, alpha 0.5)
    mpc = TrackingMPC(make_params("continuous", sqp, tol, PAPER))
    results[f"episode_discs_continuous_paper_sqp{sqp}_alpha0.5"] = episode(mpc, wave, discs, 0.5, args.seconds, start)
    if SHIPPED.name != BRAKING.name:  # the previous default, same rows and alpha
        mpc = TrackingMPC(make_params("discrete", sqp, tol, BRAKING))
        results[f"episode_discs_discrete_braking_sqp{sqp}_alpha{alpha:g}"] = episode(
            mpc, wave, discs, alpha, args.seconds, start)
    certified_name = f"{main_name}_certified"
    if CFG.mpc.certify_first_input:  # the shipped cycle: the plan's first input certified on the model
        mpc = TrackingMPC(make_params(cfg_mpc.barrier_form, sqp, tol))
        certificate = OneStepCertificate(SHIPPED, QPFilter(runtime_params.filter_params(CFG)), CFG.rates.control_dt)
        results[certified_name] = episode(mpc, wave, discs, alpha, args.seconds, start, certificate)
    mpc = TrackingMPC(make_params("discrete", sqp, tol))
    results[f"episode_discs_nocbf_sqp{sqp}"] = episode(mpc, wave, discs, None, args.seconds, start)
    for form in FORMS:
        for iterations in (1, 2, 3):
            for wall_alpha in (CFG.zcbf.mpc.alpha_min, CFG.zcbf.mpc.alpha_max):
                mpc = TrackingMPC(make_params(form, iterations))
                res = episode(mpc, Line(1.5), Wall(5.0), wall_alpha, 6.0, np.array([0.0, 0.0, 0.0, 1.5]))
                results[f"wall_{form}_sqp{iterations}_alpha{wall_alpha:g}"] = res
    results.update(qp_update_vs_rebuild())
    cols = ["solve_ms_median", "solve_ms_p99", "cycle_ms_median", "qp_iterations_mean", "tracking_error_mean_m"]
    cols += ["min_clearance_m", "final_x_m", "violations", "fallbacks", "linearisation_mismatch_max_m"]
    print(f"{'case':40s} " + " ".join(f"{c[:14]:>14s}" for c in cols))
    for name, res in results.items():
        if isinstance(res, dict):
            cells = [("-" if res[c] is None else f"{res[c]:.4g}") for c in cols]
            print(f"{name:40s} " + " ".join(f"{c:>14s}" for c in cells))
    print({k: round(v, 4) for k, v in results.items() if not isinstance(v, dict)})
    main_case = results[main_name]
    summary = {
        "bench": "mpc",
        "solve_ms_median": round(main_case["solve_ms_median"], 3),
        "solve_ms_p99": round(main_case["solve_ms_p99"], 3),
        "cycle_ms_median": round(main_case["cycle_ms_median"], 3),
        "cycle_ms_p99": round(main_case["cycle_ms_p99"], 3),
        "main_case": main_name,
        "sqp_iterations": main_case["sqp_iterations_mean"],
        "violations": main_case["violations"],
        "fallbacks": main_case["fallbacks"],
        "certified_cycle_ms_median": round(results[certified_name]["cycle_ms_median"], 3)
        if certified_name in results else None,
        "certified_cycle_ms_p99": round(results[certified_name]["cycle_ms_p99"], 3)
        if certified_name in results else None,
        "qp_update_ms_median": round(results["qp_update_ms_median"], 3),
        "qp_rebuild_ms_median": round(results["qp_rebuild_ms_median"], 3),
        "cases": {k: v for k, v in results.items() if isinstance(v, dict)},
    }
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
