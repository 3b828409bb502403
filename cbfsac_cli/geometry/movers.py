"""Moving obstacles ("movers"): vertical cylinders on seeded, analytic motion profiles through a BARN world.

After DynaBARN (Nair, Xiao, Stone et al. 2022): cylinders moving on varied profiles through the arena the robot
crosses. Three profiles, each at a constant speed drawn uniformly from [speed_min, speed_max]:

- sweep: back and forth along x (across the corridor) at a fixed y, over an interval that contains the route's
  x at that y with at least `sweep_overhang` on each side, so every sweep crosses the robot's straight route;
- circle: constant speed on a circle whose disc lies inside the region (either direction);
- waypoints: straight legs between random waypoints of the region, enough legs to cover the episode; after
  the last waypoint (t > duration) the mover holds still there.

The region (`mover_region`) bounds the movers' centres: x is the arena's x-extent (geometry.bounds) less
`x_margin` on each side (BARN: [-4.25, -0.25], so a mover's body keeps off the side walls, whose inner faces
are at -4.35 and -0.15); y runs from `region_start_margin` past the start to `region_goal_margin` short of the
goal (BARN: [4.0, 12.5]). No mover STARTS within `start_clearance` of the start position or `goal_clearance`
of the goal (rejection sampling, MAX_TRIES draws, then ValueError); later they may pass anywhere in the region.

Movers are kinematic ghosts to the static world: they pass through the static cylinders and through each other.
Only the simulator (bodies, LiDAR) reads their positions; the controllers never see them.

Pure: numpy only. Units: m, s, m/s, rad.
"""

from __future__ import annotations

import bisect
import math
import zlib
from dataclasses import dataclass, field

import numpy as np

from cbfsac_cli.geometry.world import WorldGeometry

PROFILES: tuple[str, ...] = ("sweep", "circle", "waypoints")
#: Rejection-sampling budget for one mover's start (and for each waypoint) before a ValueError.
MAX_TRIES: int = 1000
#: Most waypoints one mover may need (speed * duration / waypoint_leg_min beyond this is refused).
MAX_WAYPOINTS: int = 100_000
#: Tag mixed into the movers' seed so their stream differs from every other stream of the same seed.
_STREAM_TAG: int = 0x6D6F7672  # "movr"


@dataclass(frozen=True)
class MoverParams:
    """How an episode's movers are drawn. All lengths in m, speeds in m/s."""

    count: int  # movers in the world [-]
    radius: float  # m, cylinder radius (BARN's 0.075)
    speed_min: float  # m/s
    speed_max: float  # m/s
    profiles: tuple[str, ...]  # profiles drawn from, uniformly (a subset of PROFILES)
    start_clearance: float  # m, no mover starts closer than this to the robot's start position
    goal_clearance: float  # m, no mover starts closer than this to the goal
    circle_radius_min: float  # m
    circle_radius_max: float  # m
    x_margin: float  # m, region inset from each x-side of geometry.bounds
    region_start_margin: float  # m, region begins this far past the start (along the route's y)
    region_goal_margin: float  # m, region ends this far short of the goal (along the route's y)
    sweep_overhang: float  # m, a sweep extends at least this far past the route on each side
    waypoint_leg_min: float  # m, shortest leg between consecutive waypoints

    def __post_init__(self) -> None:
        problems = _param_problems(self)
        if problems:
            raise ValueError("movers: " + "; ".join(problems))


def _param_problems(params: MoverParams) -> list[str]:
    """Human-readable reasons `params` are invalid (empty when valid)."""
    out: list[str] = []
    if isinstance(params.count, bool) or not isinstance(params.count, int | np.integer) or params.count < 0:
        out.append(f"count must be a whole number >= 0, got {params.count!r}")
    speeds = (params.speed_min, params.speed_max)
    if not (math.isfinite(speeds[0]) and math.isfinite(speeds[1]) and 0.0 <= speeds[0] <= speeds[1]):
        out.append(f"speeds need 0 <= speed_min <= speed_max (m/s), got {speeds[0]!r} .. {speeds[1]!r}")
    for name in ("radius", "circle_radius_min", "waypoint_leg_min", "sweep_overhang"):
        if not getattr(params, name) > 0.0:
            out.append(f"{name} must be > 0 m, got {getattr(params, name)!r}")
    if not params.circle_radius_min <= params.circle_radius_max:
        out.append(f"circle_radius_min {params.circle_radius_min!r} m exceeds circle_radius_max "
                   f"{params.circle_radius_max!r} m")
    for name in ("start_clearance", "goal_clearance", "x_margin", "region_start_margin", "region_goal_margin"):
        if not getattr(params, name) >= 0.0:
            out.append(f"{name} must be >= 0 m, got {getattr(params, name)!r}")
    bad = [k for k in params.profiles if k not in PROFILES]
    if not params.profiles or bad:
        out.append(f"profiles must be a non-empty selection of {PROFILES}, got {tuple(params.profiles)!r}")
    return out


@dataclass(frozen=True)
class Mover:
    """One moving cylinder; the subclasses fix `profile` and hold its parameters. `xy` / `vxy` are the plain-float
    forms of `position` / `velocity` (what MoverField stacks: a few tenths of a microsecond each)."""

    speed: float  # m/s, constant along the path
    profile: str = field(init=False, default="")

    def xy(self, t: float) -> tuple[float, float]:
        """Centre (x, y) [m] at time t [s] since the episode start."""
        raise NotImplementedError

    def vxy(self, t: float) -> tuple[float, float]:
        """Velocity (vx, vy) [m/s] at time t [s]."""
        raise NotImplementedError

    def position(self, t: float) -> np.ndarray:
        """(2,) centre (x, y) [m] at time t [s] since the episode start."""
        return np.array(self.xy(t))

    def velocity(self, t: float) -> np.ndarray:
        """(2,) velocity [m/s] at time t [s]."""
        return np.array(self.vxy(t))


@dataclass(frozen=True)
class SweepMover(Mover):
    """Triangle wave along x between x_a < x_b at height y; `phase` [m] = distance travelled on the 2 (x_b - x_a)
    loop at t = 0 (0 at x_a heading +x, x_b - x_a at x_b heading -x)."""

    x_a: float  # m
    x_b: float  # m
    y: float  # m
    phase: float  # m
    profile: str = field(init=False, default="sweep")

    def _loop(self, t: float) -> tuple[float, float]:
        """(s, half): position on the loop s in [0, 2 half) [m] and the half loop x_b - x_a [m]."""
        half = self.x_b - self.x_a
        return (self.phase + self.speed * t) % (2.0 * half), half

    def xy(self, t: float) -> tuple[float, float]:
        s, half = self._loop(t)
        return self.x_a + half - abs(s - half), self.y

    def vxy(self, t: float) -> tuple[float, float]:
        s, half = self._loop(t)
        return (self.speed if s < half else -self.speed), 0.0


@dataclass(frozen=True)
class CircleMover(Mover):
    """Constant speed on the circle (cx, cy, r); angle = phase + direction * speed / r * t [rad]."""

    cx: float  # m
    cy: float  # m
    r: float  # m
    phase: float  # rad, angle at t = 0
    direction: int  # +1 counter-clockwise, -1 clockwise
    profile: str = field(init=False, default="circle")

    def _angle(self, t: float) -> float:
        """Angle on the circle at t [rad]."""
        return self.phase + self.direction * self.speed / self.r * t

    def xy(self, t: float) -> tuple[float, float]:
        a = self._angle(t)
        return self.cx + self.r * math.cos(a), self.cy + self.r * math.sin(a)

    def vxy(self, t: float) -> tuple[float, float]:
        a, w = self._angle(t), self.direction * self.speed
        return -w * math.sin(a), w * math.cos(a)


@dataclass(frozen=True)
class WaypointMover(Mover):
    """Straight legs through `waypoints` ((x, y) [m], at least 2, consecutive ones distinct) at constant speed
    from the first one; holds at the last waypoint once it is reached."""

    waypoints: tuple[tuple[float, float], ...]
    profile: str = field(init=False, default="waypoints")
    _cum: tuple[float, ...] = field(init=False, repr=False, compare=False)  # arc length at each waypoint [m]

    def __post_init__(self) -> None:
        cum = [0.0]
        for params, q in zip(self.waypoints[:-1], self.waypoints[1:], strict=True):
            cum.append(cum[-1] + math.dist(params, q))
        object.__setattr__(self, "_cum", tuple(cum))

    def _leg(self, t: float) -> tuple[int, float]:
        """(j, s): leg index and arc length travelled [m], clipped to the path's end."""
        s = min(self.speed * t, self._cum[-1])
        return min(max(bisect.bisect_left(self._cum, s) - 1, 0), len(self._cum) - 2), s

    def xy(self, t: float) -> tuple[float, float]:
        j, s = self._leg(t)
        (x0, y0), (x1, y1) = self.waypoints[j], self.waypoints[j + 1]
        f = (s - self._cum[j]) / (self._cum[j + 1] - self._cum[j])
        return x0 + f * (x1 - x0), y0 + f * (y1 - y0)

    def vxy(self, t: float) -> tuple[float, float]:
        j, s = self._leg(t)
        if s >= self._cum[-1]:
            return 0.0, 0.0
        (x0, y0), (x1, y1) = self.waypoints[j], self.waypoints[j + 1]
        k = self.speed / (self._cum[j + 1] - self._cum[j])
        return k * (x1 - x0), k * (y1 - y0)


@dataclass(frozen=True)
class MoverField:
    """All movers of an episode, all of radius `radius` [m]."""

    movers: tuple[Mover, ...]
    radius: float  # m

    def positions(self, t: float) -> np.ndarray:
        """(K, 2) centres (x, y) [m] at time t [s], in `movers` order; (0, 2) without movers."""
        return np.array([m.xy(t) for m in self.movers], dtype=float).reshape(-1, 2)

    def velocities(self, t: float) -> np.ndarray:
        """(K, 2) velocities [m/s] at time t [s] (analytic), in `movers` order; (0, 2) without movers."""
        return np.array([m.vxy(t) for m in self.movers], dtype=float).reshape(-1, 2)


def mover_region(geometry: WorldGeometry, params: MoverParams) -> tuple[float, float, float, float]:
    """(xmin, ymin, xmax, ymax) [m] the movers' centres live in (module docstring); ValueError when empty."""
    bx0, _, bx1, _ = geometry.bounds
    sy, gy = geometry.start[1], geometry.goal[1]
    d = 1.0 if gy >= sy else -1.0
    near, far = sy + d * params.region_start_margin, gy - d * params.region_goal_margin
    x0, x1 = bx0 + params.x_margin, bx1 - params.x_margin
    if not (x0 < x1 and d * (far - near) > 0.0):
        raise ValueError(f"movers: the region x [{x0:.3f}, {x1:.3f}] m, y from {near:.3f} to {far:.3f} m is empty; "
                         "lower x_margin, region_start_margin or region_goal_margin")
    y0, y1 = sorted((near, far))
    return x0, y0, x1, y1


def route_x(geometry: WorldGeometry, y: float) -> float:
    """x [m] of the straight route start -> goal at height y [m] (the start's x for a horizontal route)."""
    (sx, sy), (gx, gy) = geometry.start[:2], geometry.goal
    return sx if gy == sy else sx + (gx - sx) * (y - sy) / (gy - sy)


def mover_rng(seed: int, world_key: str) -> np.random.Generator:
    """The movers' own stream for (episode seed, world key `SET:ID`): same inputs -> same motion, and
    independent of every other stream drawn from the same seed (a tagged SeedSequence)."""
    words = [int(seed) & 0xFFFFFFFFFFFFFFFF, zlib.crc32(world_key.encode()), _STREAM_TAG]
    return np.random.default_rng(np.random.SeedSequence(words))


def plan_movers(geometry: WorldGeometry, params: MoverParams, rng: np.random.Generator,
                duration: float) -> MoverField:
    """Draw `params.count` movers for an episode of `duration` s (waypoint lists cover it); ValueError when
    the region cannot host them or no start clear of the start/goal is found in MAX_TRIES draws."""
    if not (math.isfinite(duration) and duration >= 0.0):
        raise ValueError(f"movers: duration must be a finite number of seconds >= 0, got {duration!r}")
    region = mover_region(geometry, params)
    _check_fits(geometry, params, region)
    draw = {"sweep": _draw_sweep, "circle": _draw_circle, "waypoints": _draw_waypoints}
    movers = []
    for _ in range(params.count):
        profile = params.profiles[int(rng.integers(len(params.profiles)))]
        speed = float(rng.uniform(params.speed_min, params.speed_max))
        movers.append(draw[profile](geometry, params, region, rng, speed, duration))
    return MoverField(movers=tuple(movers), radius=params.radius)


def _check_fits(geometry: WorldGeometry, params: MoverParams, region: tuple[float, float, float, float]) -> None:
    """ValueError when a drawable profile cannot fit the region."""
    x0, y0, x1, y1 = region
    if "circle" in params.profiles and 2.0 * params.circle_radius_min > min(x1 - x0, y1 - y0):
        raise ValueError(f"movers: circle_radius_min {params.circle_radius_min} m does not fit the region "
                         f"({x1 - x0:.2f} x {y1 - y0:.2f} m)")
    if "sweep" in params.profiles:
        xs = [route_x(geometry, y) for y in (y0, y1)]
        if min(xs) - params.sweep_overhang < x0 or max(xs) + params.sweep_overhang > x1:
            raise ValueError(f"movers: the route (x {min(xs):.2f}..{max(xs):.2f} m) leaves no sweep_overhang "
                             f"{params.sweep_overhang} m inside the region x [{x0:.2f}, {x1:.2f}] m")
    if "waypoints" in params.profiles and params.waypoint_leg_min >= math.hypot(x1 - x0, y1 - y0):
        raise ValueError(f"movers: waypoint_leg_min {params.waypoint_leg_min} m exceeds the region's diagonal")


def _clear(geometry: WorldGeometry, params: MoverParams, p: tuple[float, float] | np.ndarray) -> bool:
    """Whether a start position p [m] keeps the start and goal clearances."""
    return bool(math.dist(p, geometry.start[:2]) >= params.start_clearance
                and math.dist(p, geometry.goal) >= params.goal_clearance)


def _no_start(profile: str) -> ValueError:
    """The error when no clear start was found."""
    return ValueError(f"movers: no {profile} start clear of start_clearance / goal_clearance in {MAX_TRIES} "
                      "tries; lower the clearances or enlarge the region")


def _draw_sweep(geometry: WorldGeometry, params: MoverParams, region: tuple[float, float, float, float],
                rng: np.random.Generator, speed: float, duration: float) -> Mover:
    """A sweep across the route at a random y, with a random interval and phase."""
    x0, y0, x1, y1 = region
    for _ in range(MAX_TRIES):
        y = float(rng.uniform(y0, y1))
        rx = route_x(geometry, y)
        x_a = float(rng.uniform(x0, rx - params.sweep_overhang))
        x_b = float(rng.uniform(rx + params.sweep_overhang, x1))
        m = SweepMover(speed=speed, x_a=x_a, x_b=x_b, y=y, phase=float(rng.uniform(0.0, 2.0 * (x_b - x_a))))
        if _clear(geometry, params, m.xy(0.0)):
            return m
    raise _no_start("sweep")


def _draw_circle(geometry: WorldGeometry, params: MoverParams, region: tuple[float, float, float, float],
                 rng: np.random.Generator, speed: float, duration: float) -> Mover:
    """A circle whose disc lies in the region, random radius, phase and direction."""
    x0, y0, x1, y1 = region
    r_max = min(params.circle_radius_max, (x1 - x0) / 2.0, (y1 - y0) / 2.0)
    for _ in range(MAX_TRIES):
        r = float(rng.uniform(params.circle_radius_min, r_max))
        cx, cy = float(rng.uniform(x0 + r, x1 - r)), float(rng.uniform(y0 + r, y1 - r))
        m = CircleMover(speed=speed, cx=cx, cy=cy, r=r, phase=float(rng.uniform(0.0, 2.0 * math.pi)),
                        direction=1 if rng.random() < 0.5 else -1)
        if _clear(geometry, params, m.xy(0.0)):
            return m
    raise _no_start("circle")


def _uniform_point(region: tuple[float, float, float, float], rng: np.random.Generator) -> np.ndarray:
    """A point drawn uniformly in the region [m]."""
    x0, y0, x1, y1 = region
    return np.array([rng.uniform(x0, x1), rng.uniform(y0, y1)])


def _next_waypoint(params: MoverParams, region: tuple[float, float, float, float], rng: np.random.Generator,
                   prev: np.ndarray) -> np.ndarray:
    """A uniform point of the region at least waypoint_leg_min from `prev`."""
    for _ in range(MAX_TRIES):
        p = _uniform_point(region, rng)
        if math.dist(p, prev) >= params.waypoint_leg_min:
            return p
    raise ValueError(f"movers: no waypoint {params.waypoint_leg_min} m from the last in {MAX_TRIES} tries")


def _draw_waypoints(geometry: WorldGeometry, params: MoverParams, region: tuple[float, float, float, float],
                    rng: np.random.Generator, speed: float, duration: float) -> Mover:
    """Random waypoints from a clear first one until the legs cover speed * duration [m]."""
    if speed * duration / params.waypoint_leg_min > MAX_WAYPOINTS:
        raise ValueError(f"movers: {speed:.2f} m/s for {duration} s needs over {MAX_WAYPOINTS} waypoints; "
                         "shorten the episode or raise waypoint_leg_min")
    for _ in range(MAX_TRIES):
        first = _uniform_point(region, rng)
        if _clear(geometry, params, first):
            break
    else:
        raise _no_start("waypoints")
    pts, length = [first], 0.0
    while len(pts) < 2 or length < speed * duration:
        pts.append(_next_waypoint(params, region, rng, pts[-1]))
        length += math.dist(pts[-1], pts[-2])
    return WaypointMover(speed=speed, waypoints=tuple((float(x), float(y)) for x, y in pts))
