"""Shared fixtures for the control/planning unit tests: analytic distance fields and explicit parameters.

Exact gradients and Hessians, so the ZCBF derivatives can be checked against finite differences.
"""

from __future__ import annotations

import math

import numpy as np

from cbfsac_cli.control.pd import PDGains
from cbfsac_cli.control.unicycle import InputBounds
from cbfsac_cli.dwa.costmap import padded_footprint
from cbfsac_cli.dwa.local_planner import DWAParams
from cbfsac_cli.geometry.field import FieldSample
from cbfsac_cli.planning.planner import GridView, PlannerParams

# The Jackal's limits as the project uses them (configs/default.toml holds the real values).
JACKAL_BOUNDS = InputBounds(a_min=-3.0, a_max=3.0, omega_max=1.8, v_min=0.0, v_max=2.0)
R_V = 0.333  # robot circumscribing radius [m]
D1 = 0.3  # ZCBF speed weight [s/m]; v_max d1 = 0.6 < 1


class DiscField:
    """d_o = min_k (||p - c_k|| - R_k): distance to the nearest of a few discs, exact grad and Hessian."""

    def __init__(self, centres: np.ndarray, radii: np.ndarray) -> None:
        self.centres = np.asarray(centres, dtype=float).reshape(-1, 2)
        self.radii = np.asarray(radii, dtype=float).reshape(-1)

    def _nearest(self, x: float, y: float) -> tuple[float, np.ndarray, float]:
        rel = np.array([x, y]) - self.centres
        norms = np.linalg.norm(rel, axis=1)
        k = int(np.argmin(norms - self.radii))
        return float(norms[k] - self.radii[k]), rel[k], float(norms[k])

    def sample(self, x: float, y: float) -> FieldSample:
        d, rel, norm = self._nearest(x, y)
        n = rel / norm
        hess = (np.eye(2) - np.outer(n, n)) / norm
        return FieldSample(d=d, grad=n, hess=hess)

    def distance(self, xy: np.ndarray) -> np.ndarray:
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        norms = np.linalg.norm(xy[:, None, :] - self.centres[None, :, :], axis=2)
        return (norms - self.radii[None, :]).min(axis=1)

    def gap(self, x: float, y: float) -> float:
        """Difference between the two smallest disc distances: small near a tie (non-smooth ridge)."""
        rel = np.array([x, y]) - self.centres
        dists = np.sort(np.linalg.norm(rel, axis=1) - self.radii)
        return float(dists[1] - dists[0]) if dists.size > 1 else np.inf

def random_disc_world(seed: int) -> tuple[DiscField, np.ndarray]:
    """A few random discs and a state [x, y, theta, v] outside all of them, away from distance-field ridges."""
    rng = np.random.default_rng(seed)
    k = int(rng.integers(1, 5))
    field = DiscField(rng.uniform(-3.0, 3.0, size=(k, 2)), rng.uniform(0.2, 1.0, size=k))
    while True:
        p = rng.uniform(-4.0, 4.0, size=2)
        if field.distance(p[None])[0] > 0.05 and field.gap(*p) > 0.05:
            break
    return field, np.array([p[0], p[1], rng.uniform(-math.pi, math.pi), rng.uniform(0.0, 2.0)])


def fast_into_clutter(seed: int) -> tuple[DiscField, np.ndarray] | None:
    """Small discs 0.3-2 m ahead of a robot at the origin driving 0.8-2 m/s, so the stopping path sweeps them
    (None where the draw starts within 0.4 m of a disc or on a distance-field ridge)."""
    rng = np.random.default_rng(seed)
    k = int(rng.integers(2, 8))
    field = DiscField(rng.uniform([0.3, -1.0], [2.0, 1.0], size=(k, 2)), rng.uniform(0.05, 0.3, size=k))
    x = np.array([0.0, 0.0, rng.uniform(-0.8, 0.8), rng.uniform(0.8, 2.0)])
    if field.distance(x[None, :2])[0] < 0.4 or field.gap(0.0, 0.0) < 0.02:
        return None
    return field, x


class WallField:
    """d_o = n . p - c for the half-plane wall n . p <= c (n unit): zero Hessian."""

    def __init__(self, normal: np.ndarray, offset: float) -> None:
        self.normal = np.asarray(normal, dtype=float) / np.linalg.norm(normal)
        self.offset = float(offset)

    def sample(self, x: float, y: float) -> FieldSample:
        d = float(self.normal @ [x, y] - self.offset)
        return FieldSample(d=d, grad=self.normal.copy(), hess=np.zeros((2, 2)))

    def distance(self, xy: np.ndarray) -> np.ndarray:
        return np.asarray(xy, dtype=float).reshape(-1, 2) @ self.normal - self.offset


# PD gains as tuned for the Jackal (report these to configs/default.toml [pd]).
PD_GAINS = PDGains(k_s=1.0, k_v=2.0, k_y=2.0, k_theta=3.0)


def planner_params(**overrides: float) -> PlannerParams:
    """The planner settings used in the tests (the values proposed for configs/default.toml [planner])."""
    values = dict(
        horizon_s=4.0,
        replan_hz=2.0,
        inflation=0.35,
        search_resolution=0.1,
        proximity_cost=2.0,
        proximity_band=0.5,
        v_ref=1.5,
        a_ref=1.5,
        a_lat_max=1.5,
        omega_max=1.8,
        collision_radius=0.25,
        stuck_time=5.0,
        stuck_distance=0.1,
        stuck_inflation=0.0,  # the stuck search's inflation off: tests of it pass their own
    )
    values.update(overrides)
    return PlannerParams(**values)


def disc_grid(
    centres: np.ndarray, radius: float, origin=(-2.5, -1.0), shape=(100, 210), res: float = 0.05
) -> GridView:
    """Occupancy (first index along x) with discs of `radius` [m] at `centres` (k, 2) [m]."""
    xs = origin[0] + (np.arange(shape[0]) + 0.5) * res
    ys = origin[1] + (np.arange(shape[1]) + 0.5) * res
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    occupied = np.zeros(shape, dtype=bool)
    for cx, cy in np.asarray(centres, dtype=float).reshape(-1, 2):
        occupied |= (X - cx) ** 2 + (Y - cy) ** 2 <= radius**2
    return GridView(occupied=occupied, origin=np.asarray(origin, dtype=float), resolution=res)


#: BARN's TrajectoryPlannerROS values (configs/default.toml [dwa]) at a 10 Hz control period, BARN's padded
#: footprint (0.42 x 0.33 m + 0.1 m): the DWA tests' planner.
DWA_PARAMS = DWAParams(
    acc_lim_x=10.0, acc_lim_theta=20.0, max_vel_x=0.5, min_vel_x=0.1, max_vel_theta=1.57, min_vel_theta=-1.57,
    min_in_place_vel_theta=0.314, escape_vel=-0.5, sim_time=2.0, sim_granularity=0.02, angular_sim_granularity=0.02,
    vx_samples=6, vtheta_samples=20, pdist_scale=0.75, gdist_scale=1.0, occdist_scale=0.1, meter_scoring=True,
    scale_occdist=False,
    heading_lookahead=0.325, oscillation_reset_dist=0.05, escape_reset_dist=0.1, escape_reset_theta=0.1,
    sim_period=0.1, footprint=padded_footprint(0.42, 0.33, 0.1),
)
