"""move_base around the DWA: costmaps on the sensed map, navfn's global plan, the local planner and the recovery
ladder: the BARN organisers' navigation stack (docs/dwa.md).

Per control cycle (MoveBase::executeCycle):
  costmaps   with obstacle_layer (BARN's), the costmaps' own obstacle layer fed by this cycle's scan
             (dwa.costmap.ObstacleLayer: marks within obstacle_range, frees within raytrace_range; a
             clearing recovery empties it outside its square); otherwise the sensed occupancy less the obstacles
             a clearing recovery forgot (they return once within obstacle_range, where the sensor marks them
             again); inflated (dwa.costmap);
  PLANNING   navfn from the robot to the goal, at planner_frequency while CONTROLLING and every cycle while
             PLANNING; no plan for planner_patience -> CLEARING;
  CONTROLLING  the plan pruned to 1 m before the robot and cut where it leaves the local costmap's reach, its
             path / goal distance grids, then the DWA; a legal command is sent, an illegal cycle sends zero and
             goes back to PLANNING, and after controller_patience without a legal command -> CLEARING;
  CLEARING   the next recovery behaviour, then PLANNING: clear the costmap outside a square of reset_distance
             (conservative_reset, then aggressive_reset at 4 circumscribed radii) or rotate in place a full
             turn (RotateRecovery: stops where the footprint would hit something). A legal command after
             recovering resets the ladder; with the ladder exhausted the goal is aborted (zero from then on).
Oscillation watchdog (oscillation_timeout > 0 only; BARN's 0 disables it): every cycle, once the robot is
oscillation_distance from where the watch last started, the watch restarts there (and a ladder the watchdog
started is reset); CONTROLLING more than oscillation_timeout into one watch goes to CLEARING even while the
local planner returns legal commands (its command still goes out that cycle). Each recovery restarts the watch.

Pure: numpy and dwa.costmap (scipy, skimage).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from cbfsac_cli.control.interface import SensedMap
from cbfsac_cli.control.unicycle import wrap_angle
from cbfsac_cli.dwa import costmap as cm
from cbfsac_cli.dwa.local_planner import LETHAL, Choice, DWAParams, LocalMap, TrajectoryPlanner, outline_cost


@dataclass(frozen=True)
class MoveBaseParams:
    """planner_frequency [Hz]; controller_patience, planner_patience [s]; recovery_behaviors: names in order;
    conservative_reset_distance [m] (aggressive_reset: 4 circumscribed radii); prune_distance: plan points
    before the first this close are dropped [m]; rotate_granularity: heading step of RotateRecovery's check
    [rad]; rotate_tolerance: its yaw tolerance [rad]; costmap: the costmaps' settings; oscillation_timeout [s],
    oscillation_distance [m]: the watchdog (module doc); obstacle_layer: build the costmaps from the scans
    (dwa.costmap.ObstacleLayer) rather than the sensed map; raytrace_range: how far its beams free cells [m]."""

    planner_frequency: float
    controller_patience: float
    planner_patience: float
    recovery_behaviors: tuple[str, ...]
    conservative_reset_distance: float
    prune_distance: float
    rotate_granularity: float
    rotate_tolerance: float
    costmap: cm.CostmapParams
    oscillation_timeout: float
    oscillation_distance: float
    obstacle_layer: bool
    raytrace_range: float


@dataclass(frozen=True)
class Command:
    """What one cycle sends: vx [m/s], vtheta [rad/s]; state: the move_base state that produced it; kind: the
    DWA's choice (forward | rotate | escape), a recovery's name, "stop" or "aborted"."""

    vx: float
    vtheta: float
    state: str
    kind: str


@dataclass
class _Rotation:
    """A RotateRecovery in progress: the heading it started at [rad] and whether it has passed the half turn."""

    start: float
    got_180: bool = False


@dataclass
class Counters:
    """What happened over an episode: cycles per command kind, recoveries run, plan failures, aborted."""

    kinds: dict[str, int] = field(default_factory=dict)
    recoveries: int = 0
    plan_failures: int = 0
    aborted: bool = False


class MoveBase:
    """The navigation stack of module doc; `step` once per control cycle."""

    def __init__(self, params: MoveBaseParams, dwa: DWAParams) -> None:
        self.params = params
        self.dwa = dwa
        self.local_planner = TrajectoryPlanner(dwa)
        self.circumscribed = cm.circumscribed_radius(params.costmap.footprint)
        self.global_planner = cm.GlobalPlanner()
        self.reset()

    def reset(self) -> None:
        self.local_planner.reset()
        self.state = "PLANNING"
        self.trigger = ""
        self.recovery_index = 0
        self.plan: np.ndarray | None = None
        self.last_plan_t = -math.inf
        self.last_valid_plan = 0.0
        self.last_valid_control = 0.0
        self.rotation: _Rotation | None = None
        self.cleared: np.ndarray | None = None
        self.layer: cm.ObstacleLayer | None = None
        self.counters = Counters()
        self.oscillation_xy = np.zeros(2)
        self.last_oscillation_reset = 0.0
        self._started = False
        self._cost_key: bytes | None = None
        self._cost = np.zeros((0, 0), dtype=np.uint8)

    # ------------------------------------------------------------------------------------------- cycle
    def step(self, pose: np.ndarray, vel: np.ndarray, sensed: SensedMap, goal: np.ndarray, t: float) -> Command:
        """The command for pose (x, y, theta), velocity (vx, vtheta), the sensed map and the goal (2,) at t [s]."""
        if not self._started:  # the goal arrives: both patience clocks and the oscillation watch start now
            self._started, self.last_valid_plan, self.last_valid_control = True, t, t
            self.oscillation_xy, self.last_oscillation_reset = np.array(pose[:2], dtype=float), t
        self._watch_oscillation(pose, t)
        cost = self._costmap(sensed, pose)
        command = self._cycle(pose, vel, sensed, cost, np.asarray(goal, dtype=float), t)
        self.counters.kinds[command.kind] = self.counters.kinds.get(command.kind, 0) + 1
        return command

    def _cycle(self, pose: np.ndarray, vel: np.ndarray, sensed: SensedMap, cost: np.ndarray, goal: np.ndarray,
               t: float) -> Command:
        if self.state == "ABORTED":
            return Command(0.0, 0.0, self.state, "aborted")
        if self.state == "RECOVERING":
            command = self._rotate(pose, sensed, cost)
            if command is not None:
                return command
            self._back_to_planning(t)
        if self.state == "CLEARING":
            return self._clearing(pose, sensed, cost, t)
        planned = self._global_plan(pose, sensed, cost, goal, t)
        if self.state == "PLANNING":
            if planned:
                self.state = "CONTROLLING"
                if self.trigger == "planning":
                    self.recovery_index = 0
            elif t - self.last_valid_plan > self.params.planner_patience:
                self.state, self.trigger = "CLEARING", "planning"
                return Command(0.0, 0.0, self.state, "stop")
            else:
                return Command(0.0, 0.0, self.state, "stop")
        return self._control(pose, vel, sensed, cost, t)

    def _watch_oscillation(self, pose: np.ndarray, t: float) -> None:
        """Restart the oscillation watch once the robot has moved oscillation_distance (executeCycle's top)."""
        if np.linalg.norm(np.asarray(pose[:2]) - self.oscillation_xy) >= self.params.oscillation_distance:
            self.oscillation_xy, self.last_oscillation_reset = np.array(pose[:2], dtype=float), t
            if self.trigger == "oscillation":
                self.recovery_index = 0

    def _control(self, pose: np.ndarray, vel: np.ndarray, sensed: SensedMap, cost: np.ndarray, t: float) -> Command:
        timeout = self.params.oscillation_timeout
        if timeout > 0.0 and t - self.last_oscillation_reset > timeout:
            self.state, self.trigger = "CLEARING", "oscillation"  # this cycle's command still goes out
        choice = self._local_plan(pose, vel, sensed, cost)
        if choice is not None and choice.valid:
            self.last_valid_control = t
            if self.trigger == "controlling":
                self.recovery_index = 0
            return Command(choice.vx, choice.vtheta, self.state, choice.kind)
        if t - self.last_valid_control > self.params.controller_patience:
            self.state, self.trigger = "CLEARING", "controlling"
        else:
            self.state, self.last_valid_plan = "PLANNING", t
        return Command(0.0, 0.0, self.state, "stop")

    # ------------------------------------------------------------------------------------------ costmaps
    def _costmap(self, sensed: SensedMap, pose: np.ndarray) -> np.ndarray:
        """The inflated costs of the obstacles (the costmaps' own obstacle layer, or the sensed map's less the
        ones a recovery cleared), plus the closed cells."""
        if self.params.obstacle_layer and sensed.scan is not None:
            occupied = self._layer(sensed).update(sensed.scan, pose, self.params.costmap.footprint)
        else:
            occupied = self._sensed_obstacles(sensed, pose)
        occupied = occupied | np.asarray(sensed.closed, dtype=bool)
        key = np.packbits(occupied).tobytes()
        if key != self._cost_key:
            self._cost_key = key
            self._cost = cm.inflate(occupied, sensed.resolution, self.params.costmap)
        return self._cost

    def _sensed_obstacles(self, sensed: SensedMap, pose: np.ndarray) -> np.ndarray:
        """The sensed map's obstacles less the ones a clearing recovery forgot that are not yet back within
        obstacle_range (where the sensor marks them again)."""
        occupied = np.asarray(sensed.occupied, dtype=bool)
        if self.cleared is None:
            return occupied
        self.cleared &= ~cm.within(occupied.shape, pose[:2], self.params.costmap.obstacle_range, sensed.origin,
                                   sensed.resolution)
        return occupied & ~self.cleared

    def _layer(self, sensed: SensedMap) -> cm.ObstacleLayer:
        """The costmaps' own obstacle layer on the sensed map's grid (made on the first scan)."""
        if self.layer is None or self.layer.lethal.shape != sensed.occupied.shape:
            self.layer = cm.ObstacleLayer(sensed.occupied.shape, sensed.origin, sensed.resolution,
                                          self.params.costmap.obstacle_range, self.params.raytrace_range)
        return self.layer

    def _global_plan(self, pose: np.ndarray, sensed: SensedMap, cost: np.ndarray, goal: np.ndarray,
                     t: float) -> bool:
        """Plan when due (always while PLANNING); True when this cycle made a plan."""
        due = t - self.last_plan_t >= 1.0 / self.params.planner_frequency - 1e-9
        if self.state != "PLANNING" and not due:
            return False
        self.last_plan_t = t
        start = cm.cell_of(pose[:2], sensed.origin, sensed.resolution)
        cells = self.global_planner.plan(cost, start, cm.cell_of(goal, sensed.origin, sensed.resolution))
        if cells is None:
            self.counters.plan_failures += 1
            return False
        self.plan = sensed.origin + (cells + 0.5) * sensed.resolution
        self.last_valid_plan = t
        return True

    def _local_plan(self, pose: np.ndarray, vel: np.ndarray, sensed: SensedMap, cost: np.ndarray) -> Choice | None:
        """The DWA's choice on the local costmap around the robot, None without a plan there."""
        built = local_map(cost, self.plan, pose, sensed.origin, sensed.resolution, self.params)
        if built is None:
            return None
        local, goal_distance = built
        return self.local_planner.find_best(pose, vel, local, goal_distance)

    # ------------------------------------------------------------------------------------------ recovery
    def _back_to_planning(self, t: float) -> None:
        """After a recovery: plan again, the robot given a new oscillation_timeout to move."""
        self.state, self.last_valid_plan, self.rotation = "PLANNING", t, None
        self.last_oscillation_reset = t

    def _clearing(self, pose: np.ndarray, sensed: SensedMap, cost: np.ndarray, t: float) -> Command:
        """Run the next recovery behaviour (or abort when none is left)."""
        behaviours = self.params.recovery_behaviors
        if self.recovery_index >= len(behaviours):
            self.state, self.counters.aborted = "ABORTED", True
            return Command(0.0, 0.0, self.state, "aborted")
        name = behaviours[self.recovery_index]
        self.recovery_index += 1
        self.counters.recoveries += 1
        if name == "rotate_recovery":
            self.state, self.rotation = "RECOVERING", _Rotation(start=float(pose[2]))
            command = self._rotate(pose, sensed, cost)
            if command is not None:
                return command
        else:
            side = (self.params.conservative_reset_distance if name == "conservative_reset"
                    else 4.0 * self.circumscribed)
            if self.layer is not None:
                self.layer.clear_outside(pose[:2], side)
            else:
                cleared = self.cleared if self.cleared is not None else np.zeros(sensed.occupied.shape, dtype=bool)
                self.cleared = cm.clear_outside(np.asarray(sensed.occupied, dtype=bool), cleared, pose[:2], side,
                                                sensed.origin, sensed.resolution)
        self._back_to_planning(t)
        return Command(0.0, 0.0, "CLEARING", name)

    def _rotate(self, pose: np.ndarray, sensed: SensedMap, cost: np.ndarray) -> Command | None:
        """One cycle of RotateRecovery (a full counter-clockwise turn); None once done or blocked."""
        rot, p = self.rotation, self.params
        assert rot is not None
        theta = float(pose[2])
        if rot.got_180 and abs(float(wrap_angle(theta - rot.start))) <= p.rotate_tolerance:
            return None
        if not rot.got_180:
            to_180 = abs(float(wrap_angle(theta - (rot.start + math.pi))))
            left = math.pi + to_180
            rot.got_180 = to_180 < p.rotate_tolerance
        else:
            left = abs(float(wrap_angle(theta - rot.start)))
        if not rotation_clear(pose, left, cost, sensed, self.dwa.footprint, p.rotate_granularity):
            return None
        d = self.dwa
        speed = min(max(math.sqrt(2.0 * d.acc_lim_theta * left), d.min_in_place_vel_theta), d.max_vel_theta)
        return Command(0.0, speed, self.state, "rotate_recovery")


def rotation_clear(pose: np.ndarray, sweep: float, cost: np.ndarray, sensed: SensedMap, footprint: np.ndarray,
                   granularity: float) -> bool:
    """Whether the footprint stays off LETHAL cells turning in place from pose through `sweep` [rad] (CCW)."""
    angles = pose[2] + np.arange(0.0, sweep, granularity)
    if angles.size == 0:
        return True
    poses = np.column_stack([np.full(angles.size, pose[0]), np.full(angles.size, pose[1]), angles])
    local = LocalMap(cost=cost, path_dist=cost, goal_dist=cost, origin=sensed.origin, resolution=sensed.resolution)
    return bool((outline_cost(poses, local, footprint) < LETHAL).all())


def local_map(cost: np.ndarray, plan: np.ndarray | None, pose: np.ndarray, origin: np.ndarray, resolution: float,
              params: MoveBaseParams) -> tuple[LocalMap, float] | None:
    """The rolling local costmap around pose with its path and goal distance grids, and the distance [m] to the
    local goal; None when no plan point lies within prune_distance (the pruned plan is empty)."""
    if plan is None or len(plan) == 0:
        return None
    near = np.linalg.norm(plan - pose[:2], axis=1)
    ahead = np.flatnonzero(near < params.prune_distance)
    if ahead.size == 0:
        return None
    half = 0.5 * params.costmap.local_size
    rest = plan[ahead[0]:]
    beyond = np.flatnonzero(np.linalg.norm(rest - pose[:2], axis=1) > half)
    rest = rest[: beyond[0]] if beyond.size else rest
    if rest.size == 0:
        return None
    window, corner = _window(cost.shape, pose[:2], half, origin, resolution)
    local_cost = cost[window]
    cells = np.floor((rest - corner) / resolution).astype(int)
    inside = np.all((cells >= 0) & (cells < np.array(local_cost.shape)), axis=1)
    cells = cells[inside]
    if cells.size == 0:
        return None
    passable = local_cost < cm.INSCRIBED
    under = cm.footprint_cells(pose, params.costmap.footprint, corner, resolution, local_cost.shape)
    with_robot = passable.copy()
    with_robot[under[:, 0], under[:, 1]] = True
    path = cm.breadth_first_distance(with_robot, cells)
    goal = cm.breadth_first_distance(passable, cells[-1:])
    local = LocalMap(cost=local_cost, path_dist=path, goal_dist=goal, origin=corner, resolution=resolution)
    goal_xy = corner + (cells[-1] + 0.5) * resolution
    return local, float(np.linalg.norm(goal_xy - pose[:2]))


def _window(shape: tuple[int, int], xy: np.ndarray, half: float, origin: np.ndarray,
            resolution: float) -> tuple[tuple[slice, slice], np.ndarray]:
    """Index window of the cells within `half` [m] of xy (both axes), clipped to the grid, and its corner [m]."""
    lo = np.maximum(np.floor((xy - half - origin) / resolution).astype(int), 0)
    hi = np.minimum(np.floor((xy + half - origin) / resolution).astype(int) + 1, np.array(shape))
    return (slice(lo[0], hi[0]), slice(lo[1], hi[1])), origin + lo * resolution
