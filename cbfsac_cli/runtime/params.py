"""The wiring: the one module that reads the resolved Config. It turns it into each part's small parameter
dataclass and builds the parts that need several of them (the controllers, the alpha sources, an episode's
parameters), so no other module of the runtime, and nothing below it, reads the config."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from cbfsac_cli.config import Config
from cbfsac_cli.control.alpha import HandSchedule
from cbfsac_cli.control.barrier import Barrier, capsule_half_length, make_barrier
from cbfsac_cli.control.interface import Controller
from cbfsac_cli.control.mpc import MPCParams
from cbfsac_cli.control.pd import PDGains
from cbfsac_cli.control.qp_filter import FilterParams
from cbfsac_cli.control.trackers import (
    MPCController,
    MPCSetup,
    PDController,
    PDSetup,
    UnstickSetup,
    UnstickWrapper,
)
from cbfsac_cli.control.unicycle import InputBounds
from cbfsac_cli.control.unstick import UnstickParams
from cbfsac_cli.dwa.controller import DWAController, DWASetup
from cbfsac_cli.dwa.costmap import CostmapParams, padded_footprint
from cbfsac_cli.dwa.local_planner import DWAParams
from cbfsac_cli.dwa.move_base import MoveBaseParams
from cbfsac_cli.errors import ConfigError
from cbfsac_cli.geometry.movers import MoverParams
from cbfsac_cli.geometry.occupancy import MapParams
from cbfsac_cli.modes import CBF_MODES, CONTROLLERS, CbfMode, ControllerName, has_zcbf
from cbfsac_cli.planning.planner import PlannerParams
from cbfsac_cli.rl.alpha_update import AlphaBounds
from cbfsac_cli.rl.reward import RewardWeights
from cbfsac_cli.rl.sac import SACAgent, SACParams
from cbfsac_cli.rl.state import StateNormalisation
from cbfsac_cli.runtime.episode.alpha_sources import AlphaSource, ConstantAlpha, NoZcbf, SacAlpha, ScheduledAlpha
from cbfsac_cli.runtime.episode.cycle import EpisodeParams
from cbfsac_cli.sim.env import ModelSpread, Realism, SimParams, worst_braking
from cbfsac_cli.sim.lidar import LidarParams
from cbfsac_cli.sim.odometry import OdometryNoise
from cbfsac_cli.sim.robot import WHEEL_LATERAL_FRICTION, RobotProfile


def _build(cls: type[Any], section: object, **given: object) -> Any:
    """The parameter dataclass `cls` with each field read from the config section's value of the same name, or
    taken from `given` (a derived value, or one named otherwise in the config); lists become tuples (the
    dataclasses are frozen and hashed). A field neither has is a wiring error: ValueError names it. So a new
    configured value is declared once, in configs/default.toml and its section, and used through its field."""
    values: dict[str, object] = {}
    for f in dataclasses.fields(cls):
        if f.name in given:
            values[f.name] = given[f.name]
        elif hasattr(section, f.name):
            value = getattr(section, f.name)
            values[f.name] = tuple(value) if isinstance(value, list) else value
        else:
            raise ValueError(f"{cls.__name__}.{f.name}: neither in the config section nor given")
    unknown = set(given) - set(values)
    if unknown:
        raise ValueError(f"{cls.__name__} has no field {', '.join(sorted(unknown))}")
    return cls(**values)


def robot_profile(cfg: Config, controller: str = ControllerName.mpc) -> RobotProfile:
    """The simulated body and its limits; the DWA alone may reverse, down to dwa.escape_vel (the MPC and PD only
    in a deadlock manoeuvre, per step: ControlStep.v_floor)."""
    r = cfg.robot
    v_min = min(r.v_min, cfg.dwa.escape_vel) if controller == ControllerName.dwa else r.v_min
    return _build(RobotProfile, r, v_min=v_min, payload=0.0)  # payload: the model spread draws one per episode


def realism(cfg: Config) -> Realism:
    """How the simulated robot differs from its controllers' ideal: the latency, the pose estimate's errors
    (odometry.estimate) and the model spread (spread.enabled); configs/ideal.toml turns all three off."""
    o, s = cfg.odometry, cfg.spread
    odometry = _build(OdometryNoise, o) if o.estimate else None
    spread = _build(ModelSpread, s) if s.enabled else None
    return Realism(latency_s=cfg.robot.latency_s, odometry=odometry, spread=spread)


def mover_params(cfg: Config, count: int) -> MoverParams:
    """`count` movers drawn as movers.* says."""
    return _build(MoverParams, cfg.movers, count=count)


def episode_retries(cfg: Config) -> int:
    """How many times an episode lost with its worker is run again before the run fails (episode.retries)."""
    return cfg.episode.retries


def robot_name(cfg: Config) -> str:
    """The robot profile's name (robot.name: jackal, spot, ...)."""
    return cfg.robot.name


def unstick_params(cfg: Config) -> UnstickParams:
    return _build(UnstickParams, cfg.unstick, turn_rate=min(cfg.unstick.turn_rate, cfg.robot.omega_max))


def lidar_params(cfg: Config) -> LidarParams:
    return _build(LidarParams, cfg.sensor)


def control_hz(cfg: Config, controller: str = ControllerName.mpc) -> float:
    """Control rate [Hz] of an episode: rates.control_hz, the DWA's own dwa.controller_frequency."""
    return cfg.dwa.controller_frequency if controller == ControllerName.dwa else cfg.rates.control_hz


def sim_params(cfg: Config, controller: str = ControllerName.mpc) -> SimParams:
    return SimParams(control_hz=control_hz(cfg, controller), physics_hz=cfg.rates.physics_hz,
                     solver_iterations=cfg.rates.solver_iterations,
                     timeout_s=cfg.episode.timeout_s, success_radius=cfg.episode.success_radius)


def map_params(cfg: Config) -> MapParams:
    return _build(MapParams, cfg.map)


def input_bounds(cfg: Config) -> InputBounds:
    r = cfg.robot
    return InputBounds(a_min=-r.a_max, a_max=r.a_max, omega_max=r.omega_max, v_min=r.v_min, v_max=r.v_max)


def planner_params(cfg: Config, controller: str = ControllerName.mpc) -> PlannerParams:
    """The planner of the profile in force (planner.profile), capped by the robot's limits. The DWA baseline plans
    its own path (dwa.move_base); beside it the loop's planner runs in the cautious profile whatever
    planner.profile says, for the logged progress rho only."""
    p = cfg.planner.cautious if controller == ControllerName.dwa else cfg.planner.active
    return PlannerParams(
        horizon_s=p.horizon_s, replan_hz=p.replan_hz, inflation=p.inflation,
        search_resolution=cfg.planner.search_resolution, proximity_cost=p.proximity_cost,
        proximity_band=p.proximity_band, v_ref=min(p.v_ref, cfg.robot.v_max), a_ref=min(p.a_ref, cfg.robot.a_max),
        a_lat_max=p.a_lat_max, omega_max=cfg.robot.omega_max, collision_radius=cfg.planner.collision_radius,
        stuck_time=cfg.planner.stuck_time, stuck_distance=cfg.planner.stuck_distance,
        stuck_inflation=cfg.planner.stuck_inflation,
    )


def barrier(cfg: Config) -> Barrier:
    """The ZCBF of zcbf.form, built once per episode runner / controller. What it assumes of the robot: it reacts
    within zcbf.reaction_time plus the command latency robot.latency_s (the distance covered before braking
    bites), and brakes at zcbf.a_brake, which every robot the model spread draws must deliver (ConfigError
    otherwise, with the worst case's figure: sim.env.worst_braking)."""
    z = cfg.zcbf
    if z.form in ("stopping", "braking"):
        realism_now = realism(cfg)
        worst = worst_braking(robot_profile(cfg), realism_now.spread, WHEEL_LATERAL_FRICTION)
        if z.a_brake > worst:
            raise ConfigError(f"zcbf.a_brake ({z.a_brake:g} m/s^2) is more than the worst robot of the model spread "
                              f"can brake ({worst:.3g} m/s^2: the heaviest payload on the weakest motors, or the "
                              "slickest floor): lower it or narrow spread.*")
    half_length = capsule_half_length(cfg.robot.length, cfg.robot.width, z.capsule_radius) if cfg.capsule else 0.0
    return make_barrier(z.form, cfg.barrier_radius, z.d1, z.a_brake, z.reaction_time + cfg.robot.latency_s,
                        z.recovery_rate, half_length)


def pd_gains(cfg: Config) -> PDGains:
    return _build(PDGains, cfg.pd)


def filter_params(cfg: Config) -> FilterParams:
    return _build(FilterParams, cfg.filter)


def mpc_params(cfg: Config) -> MPCParams:
    return _build(MPCParams, cfg.mpc, bounds=input_bounds(cfg), barrier=barrier(cfg))


def _zcbf_section(controller: str) -> str:
    """The zcbf.<section> whose alpha settings `controller` runs with: its own, the PD's for the DWA (which has no
    alpha: the state's alpha slot and the reward's b(alpha) of its logged rows)."""
    return ControllerName.pd.value if controller == ControllerName.dwa else str(controller)


def alpha_bounds(cfg: Config, controller: str) -> AlphaBounds:
    """alpha's bounds and rates for `controller` (the DWA's are the PD's, see _zcbf_section)."""
    b = cfg.zcbf_of(_zcbf_section(controller))  # type: ignore[arg-type]
    return AlphaBounds(alpha_min=b.alpha_min, alpha_max=b.alpha_max, alpha_dot_min=b.alpha_dot_min,
                       alpha_dot_max=b.alpha_dot_max)


def hand_schedule(cfg: Config, controller: str) -> HandSchedule:
    """The hand schedule of `controller` (zcbf.<controller>.schedule_*)."""
    b = cfg.zcbf_of(controller)  # type: ignore[arg-type]
    return HandSchedule(b.schedule_alpha_near, b.schedule_alpha_far, b.schedule_time_far, cfg.barrier_radius,
                        b.schedule_on, b.schedule_h_far)


def state_normalisation(cfg: Config, controller: str) -> StateNormalisation:
    b = cfg.zcbf_of(controller)  # type: ignore[arg-type]
    r = cfg.robot
    return StateNormalisation(v_max=r.v_max, a_max=r.a_max, omega_max=r.omega_max, d_max=cfg.sac.norm_d_max,
                              alpha_min=b.alpha_min, alpha_max=b.alpha_max, h_scale=cfg.sac.norm_h_scale,
                              relative_bearing=cfg.sac.relative_bearing)


def sac_params(cfg: Config) -> SACParams:
    s = cfg.sac
    return _build(SACParams, s, hidden_sizes=tuple(s.hidden), initial_beta=s.init_temperature)


@dataclasses.dataclass(frozen=True)
class TrainingDefaults:
    """What `collect` and `train` do when the command line does not say: episodes per world, SAC updates per
    finished episode (and per `train` round), the mini-batch size, and N_r, the new transitions between
    `train --watch` rounds."""

    episodes_per_world: int
    updates_per_episode: int
    batch_size: int
    retrain_every: int


def training_defaults(cfg: Config) -> TrainingDefaults:
    return TrainingDefaults(episodes_per_world=cfg.train.episodes_per_world,
                            updates_per_episode=cfg.sac.updates_per_episode, batch_size=cfg.sac.batch_size,
                            retrain_every=cfg.train.retrain_every)


def alpha_range(cfg: Config, controller: str) -> tuple[float, float]:
    """[alpha_min, alpha_max] of `controller`'s ZCBF (zcbf.<controller>)."""
    b = cfg.zcbf_of(controller)  # type: ignore[arg-type]
    return b.alpha_min, b.alpha_max


def replay_window(cfg: Config) -> tuple[int, int]:
    """(B, N_d): the mini-batch size of a SAC update and how many of the newest tuples it draws from."""
    return cfg.sac.batch_size, cfg.sac.replay_capacity


def stored_alpha_rates(config: Mapping[str, Any], controller: str) -> tuple[float, float] | None:
    """(alpha_dot_min, alpha_dot_max) of `controller` in a run's stored config (the dict Config.to_json wrote),
    None where it lacks them; the DWA's are the PD's, as in alpha_bounds."""
    try:
        section = config["zcbf"][_zcbf_section(controller)]
        return float(section["alpha_dot_min"]), float(section["alpha_dot_max"])
    except (KeyError, TypeError, ValueError):
        return None


def run_alpha(rows: Sequence[Mapping[str, Any]], config: Mapping[str, Any]) -> str | None:
    """An eval run's alpha label (store.runs.RunInfo.alpha) from its rows (EvalRow fields) and its stored config:
    the constant ("1.5", zcbf.<controller>.alpha_const where the row gave none), or "none", "schedule",
    "sac vN"; None for a run of several rows (each episode records its own)."""
    if len(rows) != 1:
        return None
    row = rows[0]
    cbf = row.get("cbf")
    if cbf == CbfMode.const:
        alpha = row.get("alpha")
        if alpha is None:
            alpha = config.get("zcbf", {}).get(row.get("controller"), {}).get("alpha_const")
        return None if alpha is None else repr(float(alpha))
    if cbf == CbfMode.sac:
        version = row.get("policy_version")
        return "sac" if version is None else f"sac v{version}"
    return str(cbf) if cbf in (CbfMode.none, CbfMode.schedule) else None


def reward_weights(cfg: Config) -> RewardWeights:
    """The reward's weights and forms; the shaped d_o term discounts with the SAC's gamma."""
    r = cfg.reward
    return _build(RewardWeights, r, collision_reward=r.collision, gamma=cfg.sac.gamma, goal_reward=r.goal)


def dwa_footprint(cfg: Config) -> np.ndarray:
    """BARN's padded Jackal footprint (4, 2) [m]."""
    d = cfg.dwa
    return padded_footprint(d.footprint_length, d.footprint_width, d.footprint_padding)


def dwa_params(cfg: Config) -> DWAParams:
    d = cfg.dwa
    return _build(DWAParams, d, sim_period=d.sim_period or 1.0 / d.controller_frequency, footprint=dwa_footprint(cfg))


def move_base_params(cfg: Config) -> MoveBaseParams:
    d = cfg.dwa
    costmap = _build(CostmapParams, d, footprint=dwa_footprint(cfg), local_size=d.local_costmap_size)
    return _build(MoveBaseParams, d, costmap=costmap)


# ------------------------------------------------------------------------------------- the parts built here
def pd_setup(cfg: Config) -> PDSetup:
    return PDSetup(gains=pd_gains(cfg), bounds=input_bounds(cfg), filter=filter_params(cfg), barrier=barrier(cfg),
                   dt=cfg.rates.control_dt, barrier_form=cfg.pd.barrier_form)


def mpc_setup(cfg: Config) -> MPCSetup:
    # Barrier rows only where the ESDF is not saturated: within 2 sqrt(2) cells (the bicubic stencil) of
    # esdf_max_distance the clipped grid values make grad d_o fall from unit length to 0 in about a cell,
    # so h drops by up to a factor e there and its derivatives are meaningless (see TrackingMPC).
    cutoff = cfg.map.esdf_max_distance - 3.0 * cfg.map.resolution
    return MPCSetup(mpc=mpc_params(cfg), barrier_cutoff=cutoff, certify_first_input=cfg.mpc.certify_first_input,
                    filter=filter_params(cfg), control_dt=cfg.rates.control_dt)


def unstick_setup(cfg: Config, barrier_of_inner: Barrier) -> UnstickSetup:
    return UnstickSetup(unstick=unstick_params(cfg), barrier=barrier_of_inner, bounds=input_bounds(cfg),
                        dt=cfg.rates.control_dt)


def dwa_setup(cfg: Config) -> DWASetup:
    return DWASetup(move_base=move_base_params(cfg), dwa=dwa_params(cfg),
                    dt=1.0 / control_hz(cfg, ControllerName.dwa), a_max=cfg.robot.a_max,
                    omega_max=cfg.robot.omega_max)


def make_controller(name: str, cfg: Config) -> Controller:
    """The controller `name` (mpc, pd, dwa); the MPC and PD with the deadlock manoeuvre where unstick.enabled."""
    if name == ControllerName.pd:
        pd = PDController(pd_setup(cfg))
        return UnstickWrapper(pd, unstick_setup(cfg, pd.barrier)) if cfg.unstick.enabled else pd
    if name == ControllerName.mpc:
        mpc = MPCController(mpc_setup(cfg))
        return UnstickWrapper(mpc, unstick_setup(cfg, mpc.params.barrier)) if cfg.unstick.enabled else mpc
    if name == ControllerName.dwa:
        return DWAController(dwa_setup(cfg))
    raise ValueError(f"unknown controller {name!r} (known: {', '.join(CONTROLLERS)})")


def alpha_source(cfg: Config, controller: str, cbf: str, alpha: float | None = None, agent: SACAgent | None = None,
                 explore: bool = False, rng: np.random.Generator | None = None) -> AlphaSource:
    """Where an episode's alpha comes from: no ZCBF (cbf none, or the DWA), the constant `alpha` (default
    zcbf.<controller>.alpha_const), the hand schedule, or SAC with `agent` (None with explore: random actions from
    `rng`). The SAC source scales the unit action with the rates the agent recorded (today's config for random
    actions or a policy without them): a `--set zcbf.*.alpha_dot_max` must not rescale what a trained actor emits,
    and the learner unscales each tuple with the same rates (learner.collection_rates)."""
    if cbf == CbfMode.none or not has_zcbf(controller):
        return NoZcbf()
    if cbf == CbfMode.const:
        default = cfg.zcbf_of(controller).alpha_const  # type: ignore[arg-type]
        return ConstantAlpha(alpha if alpha is not None else default)
    if cbf == CbfMode.schedule:
        return ScheduledAlpha(hand_schedule(cfg, controller))
    if cbf != CbfMode.sac:
        raise ValueError(f"unknown ZCBF mode {cbf!r} (known: {', '.join(CBF_MODES)})")
    bounds = alpha_bounds(cfg, controller)
    recorded = getattr(agent, "alpha_bounds", None)
    if recorded is not None:
        bounds = dataclasses.replace(bounds, alpha_dot_min=recorded.alpha_dot_min,
                                     alpha_dot_max=recorded.alpha_dot_max)
    return SacAlpha(agent, bounds, explore, rng if rng is not None else np.random.default_rng())


def episode_params(cfg: Config, controller: str) -> EpisodeParams:
    """What an episode of `controller` needs from the config (runtime.episode.loop)."""
    return EpisodeParams(
        controller=controller, map=map_params(cfg), barrier=barrier(cfg), alpha_bounds=alpha_bounds(cfg, controller),
        reward=reward_weights(cfg), progress=cfg.reward.progress, psi_input=cfg.reward.psi_input,
        v_max=cfg.robot.v_max, gamma=cfg.sac.gamma, robot=cfg.robot.name,
        planner=planner_params(cfg, controller), robot_profile=robot_profile(cfg, controller),
        sim=sim_params(cfg, controller), lidar=lidar_params(cfg), control_hz=control_hz(cfg, controller),
        realism=realism(cfg), movers=mover_params(cfg, cfg.movers.count),
        dynamic_movers=mover_params(cfg, cfg.movers.dynamic_count),
    )
