"""The one place that turns the resolved Config into each module's small parameter dataclass."""

from __future__ import annotations

import numpy as np

from cbfsac_cli.config import Config
from cbfsac_cli.control.alpha import ContactTimeSchedule
from cbfsac_cli.control.barrier import Barrier, capsule_half_length, make_barrier
from cbfsac_cli.control.dwa import DWAParams
from cbfsac_cli.control.move_base import MoveBaseParams
from cbfsac_cli.control.mpc import MPCParams
from cbfsac_cli.control.pd import PDGains
from cbfsac_cli.control.qp_filter import FilterParams
from cbfsac_cli.control.unicycle import InputBounds
from cbfsac_cli.control.unstick import UnstickParams
from cbfsac_cli.geometry.occupancy import MapParams
from cbfsac_cli.planning.costmap import CostmapParams, padded_footprint
from cbfsac_cli.planning.planner import PlannerParams
from cbfsac_cli.rl.alpha_update import AlphaBounds
from cbfsac_cli.rl.reward import RewardWeights
from cbfsac_cli.rl.sac import SACParams
from cbfsac_cli.rl.state import StateNormalisation
from cbfsac_cli.sim.env import SimParams
from cbfsac_cli.sim.lidar import LidarParams
from cbfsac_cli.sim.robot import RobotProfile


def robot_profile(cfg: Config, controller: str = "mpc") -> RobotProfile:
    """The simulated body and its limits; the DWA alone may reverse, down to dwa.escape_vel (the MPC and PD only
    in a deadlock manoeuvre, per step: ControlStep.v_floor)."""
    r = cfg.robot
    v_min = min(r.v_min, cfg.dwa.escape_vel) if controller == "dwa" else r.v_min
    return RobotProfile(
        name=r.name, length=r.length, width=r.width, height=r.height, ground_clearance=r.ground_clearance,
        mass=r.mass, wheel_radius=r.wheel_radius, track=r.track, wheelbase=r.wheelbase, v_min=v_min,
        v_max=r.v_max, a_max=r.a_max, omega_max=r.omega_max, wheel_torque_limit=r.wheel_torque_limit,
        effective_track_factor=r.effective_track_factor, omega_accel_max=r.omega_accel_max,
    )


def unstick_params(cfg: Config) -> UnstickParams:
    u = cfg.unstick
    return UnstickParams(after_s=u.after_s, rest_speed=u.rest_speed, speed=u.speed,
                         turn_rate=min(u.turn_rate, cfg.robot.omega_max), duration_s=u.duration_s, turn_s=u.turn_s,
                         lookahead=u.lookahead)


def lidar_params(cfg: Config) -> LidarParams:
    s = cfg.sensor
    return LidarParams(fov_deg=s.fov_deg, beams=s.beams, range_min=s.range_min, range_max=s.range_max,
                       noise_std=s.noise_std, mount_x=s.mount_x, mount_z=s.mount_z)


def control_hz(cfg: Config, controller: str = "mpc") -> float:
    """Control rate [Hz] of an episode: rates.control_hz, the DWA's own dwa.controller_frequency."""
    return cfg.dwa.controller_frequency if controller == "dwa" else cfg.rates.control_hz


def sim_params(cfg: Config, controller: str = "mpc") -> SimParams:
    return SimParams(control_hz=control_hz(cfg, controller), physics_hz=cfg.rates.physics_hz,
                     solver_iterations=cfg.rates.solver_iterations,
                     timeout_s=cfg.episode.timeout_s, success_radius=cfg.episode.success_radius)


def map_params(cfg: Config) -> MapParams:
    m = cfg.map
    return MapParams(resolution=m.resolution, margin=m.margin, esdf_max_distance=m.esdf_max_distance)


def input_bounds(cfg: Config) -> InputBounds:
    r = cfg.robot
    return InputBounds(a_min=-r.a_max, a_max=r.a_max, omega_max=r.omega_max, v_min=r.v_min, v_max=r.v_max)


def planner_params(cfg: Config, controller: str = "mpc") -> PlannerParams:
    """The planner of the profile in force (planner.profile), capped by the robot's limits. The DWA baseline plans
    its own path (control.move_base); beside it the loop's planner runs in the cautious profile whatever
    planner.profile says, for the logged progress rho only."""
    p = cfg.planner.cautious if controller == "dwa" else cfg.planner.active
    return PlannerParams(
        horizon_s=p.horizon_s, replan_hz=p.replan_hz, inflation=p.inflation,
        search_resolution=cfg.planner.search_resolution, proximity_cost=p.proximity_cost,
        proximity_band=p.proximity_band, v_ref=min(p.v_ref, cfg.robot.v_max), a_ref=min(p.a_ref, cfg.robot.a_max),
        a_lat_max=p.a_lat_max, omega_max=cfg.robot.omega_max, collision_radius=cfg.planner.collision_radius,
        stuck_time=cfg.planner.stuck_time, stuck_distance=cfg.planner.stuck_distance,
        stuck_inflation=cfg.planner.stuck_inflation,
    )


def barrier(cfg: Config) -> Barrier:
    """The ZCBF of zcbf.form, built once per episode runner / controller."""
    z = cfg.zcbf
    half_length = capsule_half_length(cfg.robot.length, cfg.robot.width, z.capsule_radius) if cfg.capsule else 0.0
    return make_barrier(z.form, cfg.barrier_radius, z.d1, z.a_brake, z.reaction_time, z.recovery_rate, half_length)


def pd_gains(cfg: Config) -> PDGains:
    g = cfg.pd
    return PDGains(k_s=g.k_s, k_v=g.k_v, k_y=g.k_y, k_theta=g.k_theta)


def filter_params(cfg: Config) -> FilterParams:
    return FilterParams(method=cfg.filter.method, slack_penalty=cfg.filter.slack_penalty)


def mpc_params(cfg: Config) -> MPCParams:
    m = cfg.mpc
    return MPCParams(
        horizon=m.horizon, dt=m.dt, q=tuple(m.q), p=tuple(m.p), m=tuple(m.m),  # type: ignore[arg-type]
        bounds=input_bounds(cfg), barrier=barrier(cfg), barrier_form=m.barrier_form,
        sqp_iterations=m.sqp_iterations, sqp_step_tol=m.sqp_step_tol, time_budget_ms=m.time_budget_ms,
        slack_weight=m.slack_weight,
    )


def alpha_bounds(cfg: Config, controller: str) -> AlphaBounds:
    b = cfg.alpha_bounds("mpc" if controller == "mpc" else "pd")
    return AlphaBounds(alpha_min=b.alpha_min, alpha_max=b.alpha_max, alpha_dot_min=b.alpha_dot_min,
                       alpha_dot_max=b.alpha_dot_max)


def contact_time_schedule(cfg: Config, controller: str) -> ContactTimeSchedule:
    """The hand schedule of `controller` (zcbf.<controller>.schedule_*)."""
    b = cfg.alpha_bounds("mpc" if controller == "mpc" else "pd")
    return ContactTimeSchedule(b.schedule_alpha_near, b.schedule_alpha_far, b.schedule_time_far, cfg.barrier_radius,
                               b.schedule_on, b.schedule_h_far)


def state_normalisation(cfg: Config, controller: str) -> StateNormalisation:
    b = cfg.alpha_bounds("mpc" if controller == "mpc" else "pd")
    r = cfg.robot
    return StateNormalisation(v_max=r.v_max, a_max=r.a_max, omega_max=r.omega_max, d_max=cfg.sac.norm_d_max,
                              alpha_min=b.alpha_min, alpha_max=b.alpha_max, h_scale=cfg.sac.norm_h_scale,
                              relative_bearing=cfg.sac.relative_bearing)


def sac_params(cfg: Config) -> SACParams:
    s = cfg.sac
    return SACParams(hidden_sizes=tuple(s.hidden), lr=s.lr, gamma=s.gamma, tau=s.tau,
                     target_entropy=s.target_entropy, initial_beta=s.init_temperature)


def reward_weights(cfg: Config) -> RewardWeights:
    w = cfg.reward
    return RewardWeights(mu_d=w.mu_d, mu_rho=w.mu_rho, mu_r=w.mu_r, mu_b=w.mu_b, mu_h=w.mu_h,
                         collision_reward=w.collision, d_o_cap=w.d_o_cap)


def dwa_footprint(cfg: Config) -> np.ndarray:
    """BARN's padded Jackal footprint (4, 2) [m]."""
    d = cfg.dwa
    return padded_footprint(d.footprint_length, d.footprint_width, d.footprint_padding)


def dwa_params(cfg: Config) -> DWAParams:
    d = cfg.dwa
    return DWAParams(
        acc_lim_x=d.acc_lim_x, acc_lim_theta=d.acc_lim_theta, max_vel_x=d.max_vel_x, min_vel_x=d.min_vel_x,
        max_vel_theta=d.max_vel_theta, min_vel_theta=d.min_vel_theta, min_in_place_vel_theta=d.min_in_place_vel_theta,
        escape_vel=d.escape_vel, sim_time=d.sim_time, sim_granularity=d.sim_granularity,
        angular_sim_granularity=d.angular_sim_granularity, vx_samples=d.vx_samples, vtheta_samples=d.vtheta_samples,
        pdist_scale=d.pdist_scale, gdist_scale=d.gdist_scale, occdist_scale=d.occdist_scale,
        meter_scoring=d.meter_scoring, scale_occdist=d.scale_occdist, heading_lookahead=d.heading_lookahead,
        oscillation_reset_dist=d.oscillation_reset_dist, escape_reset_dist=d.escape_reset_dist,
        escape_reset_theta=d.escape_reset_theta, sim_period=d.sim_period or 1.0 / d.controller_frequency,
        footprint=dwa_footprint(cfg),
    )


def move_base_params(cfg: Config) -> MoveBaseParams:
    d = cfg.dwa
    costmap = CostmapParams(footprint=dwa_footprint(cfg), inflation_radius=d.inflation_radius,
                            cost_scaling_factor=d.cost_scaling_factor, obstacle_range=d.obstacle_range,
                            local_size=d.local_costmap_size)
    return MoveBaseParams(
        planner_frequency=d.planner_frequency, controller_patience=d.controller_patience,
        planner_patience=d.planner_patience, recovery_behaviors=tuple(d.recovery_behaviors),
        conservative_reset_distance=d.conservative_reset_distance, prune_distance=d.prune_distance,
        rotate_granularity=d.rotate_granularity, rotate_tolerance=d.rotate_tolerance, costmap=costmap,
        oscillation_timeout=d.oscillation_timeout, oscillation_distance=d.oscillation_distance,
        mark_within_range=d.mark_within_range,
    )
