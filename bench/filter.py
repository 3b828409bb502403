"""Time the ZCBF-QP filter paths: closed form, Clarabel direct, cvxpy + Clarabel.

Run: .venv/bin/python bench/filter.py [n_calls]
Prints one line per path, then one JSON line with median and p99 microseconds per call. Timings on a shared
machine are noisy; the instances are random (fixed seed), a mix of inactive, active and infeasible constraints.
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np

from cbfsac_cli.control.qp_filter import ClarabelFilter, CvxpyFilter, certify_closed_form
from cbfsac_cli.control.unicycle import InputBounds
from cbfsac_cli.control.zcbf import ZcbfRow

BOUNDS = InputBounds(a_min=-3.0, a_max=3.0, omega_max=1.8, v_min=0.0, v_max=2.0)


def _instances(n: int, rng: np.random.Generator) -> list[tuple[np.ndarray, ZcbfRow]]:
    """(u_Lambda, row) pairs: lf, L_g h, h and alpha drawn as before the row had its own type (same stream)."""
    out = []
    for _ in range(n):
        u, lf, lg, h, alpha = (rng.uniform(-4, 4, 2), rng.uniform(-8, 8), rng.uniform(-2, 2, 2),
                               rng.uniform(-0.5, 2.0), rng.uniform(1, 8))
        out.append((u, ZcbfRow.continuous(lf, lg, h, alpha)))
    return out


def _time(fn, instances: list[tuple]) -> np.ndarray:
    out = np.empty(len(instances))
    for k, args in enumerate(instances):
        t0 = time.perf_counter()
        fn(*args, BOUNDS)
        out[k] = time.perf_counter() - t0
    return out * 1e6


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 2000
    rng = np.random.default_rng(0)
    instances = _instances(n, rng)
    paths = {
        "closed_form": certify_closed_form,
        "clarabel": ClarabelFilter(1e4).certify,
        "cvxpy": CvxpyFilter(1e4).certify,
    }
    figures: dict[str, float] = {}
    for name, fn in paths.items():
        calls = instances if name != "cvxpy" else instances[: max(50, n // 10)]
        _time(fn, calls[:20])  # warm-up (cvxpy compiles on first solve)
        us = _time(fn, calls)
        figures[f"{name}_median_us"] = round(float(np.median(us)), 2)
        figures[f"{name}_p99_us"] = round(float(np.percentile(us, 99)), 2)
        print(f"{name:12s} median {np.median(us):9.2f} us   p99 {np.percentile(us, 99):9.2f} us   ({len(calls)} calls)")
    infeasible = sum(certify_closed_form(*args, BOUNDS)[1].infeasible for args in instances)
    figures["infeasible_fraction"] = round(infeasible / n, 3)
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
