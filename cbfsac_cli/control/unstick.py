"""Leaving a deadlock at rest on the ZCBF's boundary: a short manoeuvre at walking pace that never lowers h
below min(h, 0), or, out of a stall inside C, a creep forward that keeps h >= 0.

Traced on the alpha sweeps (test worlds x 3 trials, both trackers, every alpha): the timeouts end with the robot at
rest for 80-97 s, h within 0.07 m of 0, and u_Lambda (a ~ 3 m/s^2, |omega| ~ 1.8 rad/s) pointing into the obstacle.
The capsule footprint's ends swing toward the obstacle when it turns in place, so the barrier admits neither the
drive nor the turn the tracker asks for, and with v_min = 0 the tracker never asks to back away. A person would
reverse a little, turn toward the route and go on; move_base does the same with its recovery behaviours.

`choose` searches a few constant (v, omega) motions (back up straight, turn in place, creep forward, each held
for a second) and a retrace (backing along the robot's own trail, the way it came in: `retrace`), each followed by
a turn in place toward a point `lookahead` metres along the reference, and keeps the one that leaves the robot
best aligned with that point, admitting only motions along which h never falls below
min(h_now, 0): inside C the robot stays in C, outside it gains or keeps its distance. The ZCBF stays in force
during the manoeuvre (the episode loop checks every step against the same floor on the prediction model).

Pure: numpy only.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from cbfsac_cli.control.unicycle import arcs, wrap_angle

#: [m]: h may fall by this much below the floor (round-off of the ESDF interpolation).
H_TOLERANCE = 1e-4
#: [rad]: a manoeuvre must improve the alignment with the route by at least this much to be worth driving.
MIN_GAIN = 0.1
#: [m]: a creep out of a stall must advance at least this far to be worth driving.
MIN_ADVANCE = 0.05

#: [m]: the retrace steers its rear toward the trail point this far back along the trail (pure pursuit in reverse).
RETRACE_LOOKAHEAD = 0.25

#: h of many states (n, 4) [x, y, theta, v] -> (n,) [m].
HOfStates = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class UnstickParams:
    """after_s: time [s] held at rest (|v| < rest_speed [m/s]) by the barrier, with the tracker asking to move,
    before a manoeuvre; creep: also creep forward out of a stall (at rest for twice after_s for any reason, e.g.
    the tracker's own barrier rows holding its plan: `creep`); speed [m/s] and turn_rate [rad/s]: the manoeuvre's
    back-up / creep speed and turn rate; duration_s: how long each motion is held [s]; turn_s: the longest turn
    toward the route after it [s]; lookahead: distance along the reference to the point the robot should face
    [m]; retrace_m: how far back along its own trail the robot may reverse in one manoeuvre [m] (0: never)."""

    after_s: float
    rest_speed: float
    creep: bool
    speed: float
    turn_rate: float
    duration_s: float
    turn_s: float
    lookahead: float
    retrace_m: float


@dataclass(frozen=True)
class Manoeuvre:
    """Commands (n, 2) [v m/s, omega rad/s], one per control period, the alignment error [rad] it ends at, and
    how much of the robot's trail it drives back along [m] (0 for every motion but the retrace)."""

    commands: np.ndarray
    error: float
    retraced: float = 0.0


def _nearest(points: np.ndarray, xy: np.ndarray) -> int:
    """Index of the point of `points` (n, 2) [m] nearest xy (2,)."""
    return int(np.argmin(np.sum((points - np.asarray(xy, dtype=float)) ** 2, axis=1)))


def _along(path: np.ndarray, run: np.ndarray, s: float) -> np.ndarray:
    """The point of the polyline path (n >= 2, 2) at arc length s [m], clamped to its ends (run: its cumulative
    lengths [m], 0 first)."""
    i = min(int(np.searchsorted(run, s, side="right")) - 1, path.shape[0] - 2)
    seg = max(run[i + 1] - run[i], 1e-12)
    return path[i] + min(max((s - run[i]) / seg, 0.0), 1.0) * (path[i + 1] - path[i])


def route_target(route: np.ndarray, xy: np.ndarray, lookahead: float) -> np.ndarray:
    """The point `lookahead` [m] along the polyline `route` (n, 2) [m] past its point nearest xy (2,)."""
    rest = route[_nearest(route, xy):]
    if rest.shape[0] < 2:
        return rest[-1].copy()
    seg = np.linalg.norm(np.diff(rest, axis=0), axis=1)
    run = np.concatenate([[0.0], np.cumsum(seg)])
    if run[-1] <= lookahead:
        return rest[-1].copy()
    i = int(np.searchsorted(run, lookahead)) - 1
    frac = (lookahead - run[i]) / max(seg[i], 1e-12)
    return rest[i] + frac * (rest[i + 1] - rest[i])


def retrace(x: np.ndarray, trail: np.ndarray, params: UnstickParams, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Backing along the robot's own trail (n, 2) [m], oldest first (where it drove forward), from its point
    nearest x, at p.speed for up to p.retrace_m, the rear steered by pure pursuit toward the trail
    RETRACE_LOOKAHEAD further back: (commands (k, 2) [v, omega], the states (k, 4) they reach (exact arcs)); it
    backs k p.speed dt [m].

    The robot's body swept that ground moments ago, so backing over it needs none of the sensing a reverse into
    unseen space would (the LiDAR covers 270 degrees); h is still checked on every state by the caller. Starting
    from the nearest point lets a second retrace go on from where the first ended, and a robot that has since
    backed or crept a little find its way back onto the trail."""
    trail = np.asarray(trail, dtype=float)
    path = np.vstack([np.asarray(x[:2], dtype=float)[None], trail[: _nearest(trail, x[:2]) + 1][::-1]])
    run = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    total = min(float(run[-1]), params.retrace_m)
    steps = int(total / (params.speed * dt))
    if steps == 0:
        return np.zeros((0, 2)), np.zeros((0, 4))
    state = np.array([x[0], x[1], x[2], -params.speed], dtype=float)
    commands, states = np.zeros((steps, 2)), np.zeros((steps, 4))
    for k in range(steps):
        aim = _along(path, run, min((k * params.speed * dt) + RETRACE_LOOKAHEAD, total))
        back = state[2] + math.pi  # the direction the robot moves in when reversing
        gap = float(wrap_angle(math.atan2(aim[1] - state[1], aim[0] - state[0]) - back))
        dist = max(float(np.hypot(*(aim - state[:2]))), 1e-6)
        omega = max(-params.turn_rate, min(params.turn_rate, 2.0 * params.speed * math.sin(gap) / dist))
        state = arcs(state, -params.speed, omega, 1, dt)[0]
        commands[k], states[k] = (-params.speed, omega), state
    return commands, states


def _heading_gap(state: np.ndarray, target: np.ndarray) -> float:
    """bearing to target - heading [rad], wrapped, at one state."""
    bearing = math.atan2(target[1] - state[1], target[0] - state[0])
    return float(wrap_angle(bearing - state[2]))


def _bearing_error(state: np.ndarray, target: np.ndarray) -> float:
    """|heading - bearing to target| [rad] at one state."""
    return abs(_heading_gap(state, target))


def _admissible_steps(states: np.ndarray, h_of: HOfStates, floor: float) -> int:
    """How many of the planned states (n, 4) come before the first whose h is below floor [m]."""
    ok = h_of(states) >= floor - H_TOLERANCE
    return states.shape[0] if ok.all() else int(np.argmin(ok))


def _turn_toward(end: np.ndarray, target: np.ndarray, h_of: HOfStates, floor: float, params: UnstickParams,
                 dt: float) -> tuple[np.ndarray, float]:
    """The admissible part of a turn in place from `end` toward target: (commands (m, 2), error [rad] after it)."""
    gap = _heading_gap(end, target)
    steps = min(int(math.ceil(abs(gap) / (params.turn_rate * dt))), int(round(params.turn_s / dt)))
    if steps == 0:
        return np.zeros((0, 2)), abs(gap)
    rate = math.copysign(min(params.turn_rate, abs(gap) / (steps * dt)), gap)
    states = arcs(np.array([end[0], end[1], end[2], 0.0]), 0.0, rate, steps, dt)
    n = _admissible_steps(states, h_of, floor)  # the turn stops before its first inadmissible step
    error = _bearing_error(states[n - 1], target) if n else abs(gap)
    return np.tile([0.0, rate], (n, 1)), error


def candidates(params: UnstickParams) -> list[tuple[float, float]]:
    """The (v, omega) motions tried: back up straight, turn in place, creep forward straight or turning. Backing
    stays on the line the robot came in by: the LiDAR sees 270 degrees, so a turning reverse swings the rear into
    space it may never have sensed (traced: a rear corner reversing at 0.5 rad/s touched a wall the map lacked)."""
    turns = (-params.turn_rate, -0.5 * params.turn_rate, 0.0, 0.5 * params.turn_rate, params.turn_rate)
    return [(-params.speed, 0.0)] + [(0.0, w) for w in turns if w != 0.0] + [(params.speed, w) for w in turns]


def choose(x: np.ndarray, h_now: float, target: np.ndarray, h_of: HOfStates, params: UnstickParams,
           dt: float, trail: np.ndarray | None = None) -> Manoeuvre | None:
    """The manoeuvre from x [x, y, theta, v] (at rest) that best faces `target` (2,) [m], h never below
    min(h_now, 0); None where none improves the alignment by MIN_GAIN. With the robot's trail (n, 2) [m] (where
    it drove forward, oldest first) the retrace competes too, up to the step before h would fall below the
    floor."""
    floor = min(float(h_now), 0.0)
    here = np.array([x[0], x[1], x[2], 0.0])
    stay_turn, stay_error = _turn_toward(here, target, h_of, floor, params, dt)
    best = Manoeuvre(stay_turn, stay_error)
    steps = max(1, int(round(params.duration_s / dt)))
    for v, w in candidates(params):
        states = arcs(here, v, w, steps, dt)
        if (h_of(states) < floor - H_TOLERANCE).any():
            continue
        turn, error = _turn_toward(states[-1], target, h_of, floor, params, dt)
        if error < best.error - 1e-6:
            best = Manoeuvre(np.vstack([np.tile([v, w], (steps, 1)), turn]), error)
    if trail is not None and trail.shape[0] > 0 and params.retrace_m > 0.0:
        back, states = retrace(here, trail, params, dt)
        n = _admissible_steps(states, h_of, floor) if states.shape[0] else 0
        if n * params.speed * dt >= MIN_ADVANCE:
            turn, error = _turn_toward(states[n - 1], target, h_of, floor, params, dt)
            if error < best.error - 1e-6:
                best = Manoeuvre(np.vstack([back[:n], turn]), error, retraced=n * params.speed * dt)
    if best.commands.shape[0] == 0 or best.error > _bearing_error(here, target) - MIN_GAIN:
        return None
    return best


def creep(x: np.ndarray, h_now: float, target: np.ndarray, h_of: HOfStates, params: UnstickParams,
          dt: float) -> Manoeuvre | None:
    """Out of a stall: forward at p.speed on an arc that turns toward `target` (2,) [m] over p.duration_s, up to
    the step before h would first fall below min(h_now, 0); None where that advances less than MIN_ADVANCE.

    A stall is the MPC at rest with its plan at rest too: the discrete ZCBF lets h fall by alpha dt h per step,
    so with a small alpha in a gap narrower than the capsule's sweep its rows keep the whole horizon still. The
    creep lets h fall to the boundary (inside C, h >= 0 is what safety asks; the decay rate is caution)."""
    floor = min(float(h_now), 0.0)
    here = np.array([x[0], x[1], x[2], 0.0])
    steps = max(1, int(round(params.duration_s / dt)))
    omega = max(-params.turn_rate, min(params.turn_rate, _heading_gap(here, target) / (steps * dt)))
    states = arcs(here, params.speed, omega, steps, dt)
    n = _admissible_steps(states, h_of, floor)
    if n * params.speed * dt < MIN_ADVANCE:
        return None
    return Manoeuvre(np.tile([params.speed, omega], (n, 1)), _bearing_error(states[n - 1], target))
