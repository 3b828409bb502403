"""The typed configuration's sections: every parameter of the paper, with its type, unit and admissible range.

The values live in ONE place, `configs/default.toml` (shipped with the package); its comments give each value's
unit and source. These pydantic models only declare types, units and ranges, and the cross-section checks
(Config._cross). Resolving and loading a config (default.toml, overlays, `--set`): cbfsac_cli.config, which
re-exports every name here.
"""

from __future__ import annotations

import json
import math
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from cbfsac_cli.modes import ZCBF_CONTROLLERS, ControllerName, has_zcbf

Pos = Annotated[float, Field(gt=0)]
NonNeg = Annotated[float, Field(ge=0)]


class _Section(BaseModel):
    # allow_inf_nan: a value of inf or nan (`--set zcbf.mpc.alpha_const=inf`) is refused here, not met mid-episode.
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, allow_inf_nan=False)


class Robot(_Section):
    """Platform dimensions and motion limits (m, kg, s, rad)."""

    name: str
    length: Pos
    width: Pos
    height: Pos
    ground_clearance: Pos
    mass: Pos
    wheel_radius: Pos
    track: Pos
    wheelbase: Pos
    r_v: Pos = Field(description="m, circumscribing radius of the safe set C")
    v_min: NonNeg
    v_max: Pos
    a_max: Pos
    omega_max: Pos
    wheel_torque_limit: Pos
    effective_track_factor: Annotated[float, Field(ge=1.0, le=2.0)]
    omega_accel_max: Pos
    latency_s: Annotated[float, Field(ge=0, le=1.0, description="s, from a command's decision to the wheels")]

    @model_validator(mode="after")
    def _speeds(self) -> Robot:
        if self.v_min >= self.v_max:
            raise ValueError(f"v_min ({self.v_min}) must be below v_max ({self.v_max})")
        return self


class Sensor(_Section):
    """2-D LiDAR (deg, m)."""

    fov_deg: Annotated[float, Field(gt=0, le=360)]
    beams: Annotated[int, Field(ge=2, le=10000)]
    range_min: NonNeg
    range_max: Pos
    noise_std: NonNeg
    mount_x: float
    mount_z: Pos

    @model_validator(mode="after")
    def _ranges(self) -> Sensor:
        if self.range_min >= self.range_max:
            raise ValueError(f"range_min ({self.range_min}) must be below range_max ({self.range_max})")
        return self


Range = Annotated[list[float], Field(min_length=2, max_length=2)]


def _check_range(name: str, bounds: list[float], lo: float, hi: float) -> None:
    """`bounds` = [low, high] within [lo, hi] and low <= high, or ValueError naming the key."""
    if not lo <= bounds[0] <= bounds[1] <= hi:
        raise ValueError(f"{name} = {bounds} must be [low, high] with {lo:g} <= low <= high <= {hi:g}")


class Odometry(_Section):
    """The pose estimate the controllers act on: wheel encoders and a gyro (sim/odometry.py)."""

    estimate: bool = Field(description="act on the estimate; false: on the true pose (the ideal profile)")
    rate_hz: Annotated[float, Field(gt=0, le=1000)]
    wheel_radius_error: NonNeg = Field(description="-, std of the per-episode relative wheel-radius error")
    wheel_speed_noise: NonNeg = Field(description="rad/s, std of each wheel-speed reading")
    gyro_bias: NonNeg = Field(description="rad/s, std of the per-episode gyro bias")
    gyro_noise: NonNeg = Field(description="rad/s, std of each gyro reading")


class Spread(_Section):
    """The robot drawn per episode unlike its model (domain randomisation)."""

    enabled: bool
    payload_kg: Range
    friction: Range
    torque_scale: Range

    @model_validator(mode="after")
    def _ranges(self) -> Spread:
        _check_range("spread.payload_kg", self.payload_kg, 0.0, 1000.0)
        _check_range("spread.friction", self.friction, 0.05, 2.0)
        _check_range("spread.torque_scale", self.torque_scale, 0.05, 2.0)
        return self


class Movers(_Section):
    """Moving cylinders (geometry/movers.py): how many, how fast, on which motion profiles."""

    count: Annotated[int, Field(ge=0, le=100, description="movers in every world outside the dynamic family")]
    dynamic_count: Annotated[int, Field(ge=0, le=100, description="movers in every world of the dynamic family")]
    radius: Pos
    speed_min: NonNeg
    speed_max: NonNeg
    profiles: Annotated[list[Literal["sweep", "circle", "waypoints"]], Field(min_length=1)]
    start_clearance: NonNeg
    goal_clearance: NonNeg
    circle_radius_min: Pos
    circle_radius_max: Pos
    x_margin: NonNeg
    region_start_margin: NonNeg
    region_goal_margin: NonNeg
    sweep_overhang: Pos
    waypoint_leg_min: Pos

    @model_validator(mode="after")
    def _speeds(self) -> Movers:
        _check_range("[movers.speed_min, movers.speed_max]", [self.speed_min, self.speed_max], 0.0, 10.0)
        _check_range("[movers.circle_radius_min, movers.circle_radius_max]",
                     [self.circle_radius_min, self.circle_radius_max], 0.0, 10.0)
        return self


class Rates(_Section):
    """Loop rates (Hz)."""

    control_hz: Annotated[float, Field(gt=0, le=100)]
    physics_hz: Annotated[float, Field(ge=100, le=2000)]
    solver_iterations: Annotated[int, Field(ge=10, le=500)]

    @property
    def control_dt(self) -> float:
        """s, one control cycle."""
        return 1.0 / self.control_hz


class MapCfg(_Section):
    """Sensed occupancy map (m)."""

    resolution: Annotated[float, Field(gt=0.005, le=0.5)]
    margin: NonNeg
    esdf_max_distance: Pos


class ControllerZcbf(_Section):
    """Class-K parameter alpha of one controller: bounds, baseline, rate bounds, alpha(0)."""

    alpha_min: Pos
    alpha_max: Pos
    alpha_const: Pos
    alpha_dot_min: float
    alpha_dot_max: float
    schedule_alpha_near: Pos = Field(description="1/s, the hand schedule's alpha at time to contact 0")
    schedule_alpha_far: Pos = Field(description="1/s, its alpha once the time to contact >= schedule_time_far")
    schedule_time_far: Pos = Field(description="s, time to contact of alpha_far (schedule_on = contact_time)")
    schedule_on: Literal["h", "contact_time"] = Field(description="what the hand schedule reads: h or time to contact")
    schedule_h_far: Pos = Field(description="m, h of alpha_far (schedule_on = h)")

    @model_validator(mode="after")
    def _order(self) -> ControllerZcbf:
        if not self.alpha_min < self.alpha_max:
            raise ValueError(f"alpha_min ({self.alpha_min}) must be below alpha_max ({self.alpha_max})")
        if not self.alpha_dot_min < 0 < self.alpha_dot_max:
            raise ValueError("alpha_dot_min must be < 0 < alpha_dot_max")
        return self


class Filter(_Section):
    """ZCBF-QP filter of the PD loop."""

    method: Literal["closed_form", "clarabel", "cvxpy"]
    slack_penalty: Pos


class ZCBF(_Section):
    """Zeroing CBF h(x) (control.barrier) and its per-controller alpha settings.

    form "stopping": h = least d_o along the stopping path (length v t_r + v^2 / (2 a_brake)) - r_v; "braking":
    h = d_o - r_v - max(0, v_c) (v t_r + v^2 / (2 a_brake)); "paper": h = (d_o - r_v) exp(grad d_o . e_theta
    - v d1) (eq:h_func_def)."""

    form: Literal["stopping", "braking", "paper"]
    d1: Pos = Field(description="s/m, needs v_max * d1 < 1 (paper form)")
    a_brake: Pos = Field(description="m/s^2, braking deceleration of the stopping and braking forms, below robot.a_max")
    reaction_time: Annotated[float, Field(ge=0, le=2, description="s, drive latency of the stopping and braking forms")]
    recovery_rate: NonNeg = Field(description="1/s, least slope of the class-K function below h = 0")
    sensing_margin: Annotated[float, Field(ge=0, le=0.2, description="m, added to r_v inside h(x)")]
    footprint: Literal["capsule", "circle"] = Field(
        description="shape h(x) keeps off the obstacles: capsule (stopping form) or the r_v circle")
    capsule_radius: Pos = Field(description="m, radius of the capsule footprint, from robot.width / 2 to robot.r_v")
    mpc: ControllerZcbf
    pd: ControllerZcbf


class MPC(_Section):
    """Tracking MPC (paper VI-A)."""

    horizon: Annotated[int, Field(ge=2, le=100)]
    dt: Pos
    q: Annotated[list[NonNeg], Field(min_length=6, max_length=6)]
    p: Annotated[list[NonNeg], Field(min_length=2, max_length=2)]
    m: Annotated[list[NonNeg], Field(min_length=6, max_length=6)]
    barrier_form: Literal["discrete", "continuous"]
    certify_first_input: bool
    sqp_iterations: Annotated[int, Field(ge=1, le=20)]
    sqp_step_tol: NonNeg
    time_budget_ms: Pos
    slack_weight: Pos


class PD(_Section):
    """PD tracking gains (paper VI-B)."""

    k_s: NonNeg
    k_v: NonNeg
    k_y: NonNeg
    k_theta: NonNeg
    barrier_form: Literal["discrete", "continuous"]


class DWA(_Section):
    """The BARN organisers' DWA baseline: move_base, navfn and base_local_planner's TrajectoryPlannerROS."""

    controller_frequency: Annotated[float, Field(gt=0, le=100, description="Hz, the DWA's control rate")]
    acc_lim_x: Pos
    acc_lim_theta: Pos
    max_vel_x: Pos
    min_vel_x: NonNeg
    max_vel_theta: Pos
    min_vel_theta: Annotated[float, Field(lt=0)]
    min_in_place_vel_theta: Pos
    escape_vel: Annotated[float, Field(lt=0, description="m/s, back-up speed")]
    sim_time: Pos
    sim_granularity: Pos
    angular_sim_granularity: Pos
    vx_samples: Annotated[int, Field(ge=2, le=200)]
    vtheta_samples: Annotated[int, Field(ge=2, le=400)]
    meter_scoring: bool
    scale_occdist: bool
    pdist_scale: NonNeg
    gdist_scale: NonNeg
    occdist_scale: NonNeg
    heading_lookahead: NonNeg
    oscillation_reset_dist: NonNeg
    escape_reset_dist: NonNeg
    escape_reset_theta: NonNeg
    footprint_length: Pos
    footprint_width: Pos
    footprint_padding: NonNeg
    inflation_radius: NonNeg
    cost_scaling_factor: NonNeg
    obstacle_range: Pos
    local_costmap_size: Pos
    planner_frequency: Pos
    controller_patience: NonNeg
    planner_patience: NonNeg
    recovery_behaviors: list[Literal["conservative_reset", "aggressive_reset", "rotate_recovery"]]
    conservative_reset_distance: Pos
    prune_distance: Pos
    rotate_granularity: Pos
    rotate_tolerance: Pos
    sim_period: Annotated[float, Field(ge=0, description="s, dynamic window period; 0: 1 / controller_frequency")]
    oscillation_timeout: Annotated[float, Field(ge=0, description="s, 0 disables move_base's oscillation watchdog")]
    oscillation_distance: NonNeg
    obstacle_layer: bool
    raytrace_range: Pos

    @model_validator(mode="after")
    def _speeds(self) -> DWA:
        if self.min_vel_x >= self.max_vel_x:
            raise ValueError(f"min_vel_x ({self.min_vel_x}) must be below max_vel_x ({self.max_vel_x})")
        if self.min_in_place_vel_theta > self.max_vel_theta:
            raise ValueError("min_in_place_vel_theta must not exceed max_vel_theta")
        return self


class PlannerProfile(_Section):
    """The planner values that make a regime (planner.agile, planner.cautious)."""

    horizon_s: Pos
    replan_hz: Pos
    inflation: NonNeg
    v_ref: Pos
    a_ref: Pos
    a_lat_max: Pos
    proximity_cost: NonNeg
    proximity_band: Pos


class Planner(_Section):
    """Receding-horizon planner Pi on the sensed map: the profile in force and the values all profiles share."""

    profile: Literal["agile", "cautious"]
    search_resolution: Annotated[float, Field(gt=0.01, le=0.5)]
    collision_radius: NonNeg
    stuck_time: Pos
    stuck_distance: Pos
    stuck_inflation: NonNeg
    agile: PlannerProfile
    cautious: PlannerProfile

    @property
    def active(self) -> PlannerProfile:
        """The values of the profile in force."""
        return self.agile if self.profile == "agile" else self.cautious


class SAC(_Section):
    """Soft Actor-Critic (paper V-B/V-C)."""

    hidden: Annotated[list[Annotated[int, Field(ge=1, le=4096)]], Field(min_length=1, max_length=8)]
    lr: Annotated[float, Field(gt=0, le=1)]
    gamma: Annotated[float, Field(gt=0, le=1)]
    tau: Annotated[float, Field(gt=0, le=1)]
    batch_size: Annotated[int, Field(ge=1, le=1_000_000)]
    replay_capacity: Annotated[int, Field(ge=1)]
    updates_per_episode: Annotated[int, Field(ge=0)]
    target_entropy: float
    init_temperature: Pos
    norm_d_max: Pos
    norm_h_scale: Pos
    relative_bearing: bool


class Reward(_Section):
    """Reward R = mu_d d_o + mu_rho rho - mu_r alpha_dot^2 - mu_b b(alpha) - mu_h psi(h) (paper V-C), with the
    d_o term level or shaped, plus goal on arriving and time_cost each step (rl/reward.py)."""

    mu_d: NonNeg
    mu_rho: NonNeg
    mu_r: NonNeg
    mu_b: NonNeg
    mu_h: NonNeg
    collision: Annotated[float, Field(le=0)]
    progress: Literal["trajectory", "speed"]
    d_o_form: Literal["level", "shaped"]
    d_o_cap: NonNeg
    psi_input: Literal["applied", "wanted"]
    goal: NonNeg
    time_cost: NonNeg

    @model_validator(mode="after")
    def _cap_is_the_level_forms(self) -> Reward:
        if self.d_o_form == "shaped" and self.d_o_cap > 0.0:
            raise ValueError("reward.d_o_cap caps the level d_o term: set it to 0 with d_o_form = \"shaped\"")
        return self


class Unstick(_Section):
    """The way out of a deadlock at rest on the ZCBF's boundary (control.unstick), MPC and PD with a ZCBF."""

    enabled: bool
    after_s: Pos = Field(description="s at rest, held by the barrier, before a manoeuvre")
    rest_speed: Pos = Field(description="m/s, below this the robot counts as at rest")
    creep: bool = Field(description="also creep forward out of a stall: at rest for 2 x after_s, for any reason")
    speed: Annotated[float, Field(gt=0, le=1, description="m/s, back-up and creep speed")]
    turn_rate: Pos = Field(description="rad/s, turn rate of the manoeuvre, within robot.omega_max")
    duration_s: Pos = Field(description="s each motion is held")
    turn_s: Pos = Field(description="s, the longest turn toward the route after it")
    lookahead: Pos = Field(description="m along the reference to the point the robot should face")
    retrace_m: NonNeg = Field(description="m, how far back along its own trail the robot may reverse (0: never)")


class Train(_Section):
    """Training protocol."""

    retrain_every: Annotated[int, Field(ge=1)]
    episodes_per_world: Annotated[int, Field(ge=1)]


class Episode(_Section):
    """Episode protocol (BARN Challenge)."""

    start_x: float
    start_y: float
    start_yaw: Annotated[float, Field(ge=-math.pi, le=math.pi)]
    goal_distance: Pos
    success_radius: Pos
    timeout_s: Pos
    retries: Annotated[int, Field(ge=0)] = Field(description="runs again of an episode lost with its worker")


class Config(_Section):
    """The whole resolved configuration."""

    robot: Robot
    odometry: Odometry
    spread: Spread
    movers: Movers
    sensor: Sensor
    rates: Rates
    map: MapCfg
    filter: Filter
    zcbf: ZCBF
    mpc: MPC
    pd: PD
    dwa: DWA
    planner: Planner
    unstick: Unstick
    sac: SAC
    reward: Reward
    train: Train
    episode: Episode

    @model_validator(mode="after")
    def _cross(self) -> Config:
        if self.mpc.barrier_form == "discrete" and self.zcbf.mpc.alpha_max * self.mpc.dt > 1.0:
            # h_{k+1} >= (1 - alpha dt) h_k is meaningful only for alpha dt in (0, 1].
            raise ValueError(f"zcbf.mpc.alpha_max * mpc.dt must be <= 1 with mpc.barrier_form = 'discrete' "
                             f"(alpha_max <= {1.0 / self.mpc.dt:g} 1/s)")
        if self.pd.barrier_form == "discrete" and self.zcbf.pd.alpha_max * self.rates.control_dt > 1.0:
            raise ValueError(f"zcbf.pd.alpha_max * the control period must be <= 1 with pd.barrier_form = 'discrete' "
                             f"(alpha_max <= {self.rates.control_hz:g} 1/s)")
        if self.zcbf.form == "stopping" and self.mpc.barrier_form == "continuous":
            raise ValueError("zcbf.form = 'stopping' reads the field along the stopping path, which the continuous "
                             "MPC rows cannot: use mpc.barrier_form = 'discrete' or zcbf.form = 'braking'")
        if self.zcbf.form in ("stopping", "braking") and self.zcbf.a_brake >= self.robot.a_max:
            raise ValueError(f"zcbf.a_brake ({self.zcbf.a_brake}) must be below robot.a_max ({self.robot.a_max}): "
                             "braking must keep authority to spare")
        if self.zcbf.footprint == "capsule" and not (
                0.5 * self.robot.width < self.zcbf.capsule_radius <= self.robot.r_v):
            raise ValueError(f"zcbf.capsule_radius ({self.zcbf.capsule_radius}) must lie in (robot.width / 2, "
                             f"robot.r_v] = ({0.5 * self.robot.width:.3g}, {self.robot.r_v:.3g}] to cover the chassis")
        if self.zcbf.form == "paper" and self.robot.v_max * self.zcbf.d1 >= 1.0:
            raise ValueError(
                f"zcbf.d1 * robot.v_max = {self.zcbf.d1 * self.robot.v_max:.3g} must be < 1 (paper: v d1 in (0, 1))"
            )
        return self

    @property
    def capsule(self) -> bool:
        """h(x) keeps a capsule off the obstacles: zcbf.footprint = "capsule" with the stopping form (the point
        forms read the field at the centre only, a disc)."""
        return self.zcbf.footprint == "capsule" and self.zcbf.form == "stopping"

    @property
    def barrier_radius(self) -> float:
        """m, the radius inside h(x), the sensing margin included: the capsule's (zcbf.capsule_radius) or the
        circumscribing r_v."""
        return (self.zcbf.capsule_radius if self.capsule else self.robot.r_v) + self.zcbf.sensing_margin

    def zcbf_of(self, controller: Literal["mpc", "pd"]) -> ControllerZcbf:
        """The alpha settings (zcbf.<controller>) of a controller with a ZCBF; ValueError for any other."""
        if not has_zcbf(controller):
            raise ValueError(f"controller {controller!r} has no ZCBF (those with one: {', '.join(ZCBF_CONTROLLERS)})")
        return self.zcbf.mpc if controller == ControllerName.mpc else self.zcbf.pd

    def to_json(self) -> str:
        """The resolved config as JSON (stored with every run)."""
        return json.dumps(self.model_dump(), sort_keys=True)
