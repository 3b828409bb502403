"""`AlphaAdaptationEnv`: one step is one control cycle of the episode loop (runtime.episode.loop), the action the
rate alpha_dot of the ZCBF's class-K gain (eq:alpha_update), so any Gymnasium agent can stand in for the SAC.

The environment drives the same stages as `cbfsac eval` and `cbfsac collect` (perceive -> plan -> decide alpha ->
control -> step -> record) with the same config, simulator, planner, controller and reward; only the alpha
source differs: the action given to `step`, integrated and clipped to the controller's bounds.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import Any

import gymnasium
import numpy as np
import torch
from gymnasium import spaces

from cbfsac_cli import worldset
from cbfsac_cli.config import Config, load_config
from cbfsac_cli.control.interface import ControlStep
from cbfsac_cli.geometry.world import World
from cbfsac_cli.modes import STATE_DIM, TERMINAL_OUTCOMES, CbfMode, ControllerName, Outcome
from cbfsac_cli.rl.state import StateNormaliser
from cbfsac_cli.runtime import params
from cbfsac_cli.runtime.episode.alpha_sources import IntegratedAlpha
from cbfsac_cli.runtime.episode.loop import EpisodeLoop, EpisodeResult, EpisodeRunner, EpisodeSpec, Observation


class AlphaAdaptationEnv(gymnasium.Env):
    """Adapt alpha(t) of the ZCBF on the MPC or the PD, one control cycle per step.

    - action: Box(-1, 1, (1,)): the unit action, rescaled to alpha_dot in [alpha_dot_min, alpha_dot_max] of the
      controller (zcbf.<controller>), alpha integrated over the cycle and clipped to [alpha_min, alpha_max];
    - observation: Box(-1, 1, (9,)): the paper's state s_t = [theta v a omega d_o gamma_d rho alpha h] scaled as
      the project's SAC networks see it (rl.state.StateNormalisation: clipped to physical ranges, h through tanh);
      the raw s_t is info["state"];
    - reward: the configured reward r_k (rl.reward, the `[reward]` section);
    - terminated: collision or goal; truncated: the episode's timeout (episode.timeout_s);
    - info: "cost" (1.0 where the robot collided or h < 0, else 0.0: the safety signal for constrained RL),
      "collision", "h", "alpha", "alpha_dot", "outcome" (success / collision / timeout, or None while running),
      "intervened", "infeasible", "fallback" (what the ZCBF and the solver did), "world" and "state".

    worlds: a spec of the project's own worlds (`train`, `val`, `own:0-9`, `dynamic:test`, ...) or World objects;
    reset picks one at random (options={"world": World} picks it). The simulator's seed comes from the reset's
    seed, so a seeded reset repeats the episode exactly. After an episode ends, `episode_result` holds what
    `cbfsac collect` would store of it (row, trace, transitions): `cbfsac_cli.store.episodes.record_episode(engine,
    run_id, result.meta, result.transitions, result.trace)` writes it into a store.
    """

    metadata = {"render_modes": []}

    def __init__(self, controller: str = ControllerName.mpc, worlds: str | Sequence[World] = "train",
                 config: Config | None = None, overrides: Sequence[str] = ()) -> None:
        super().__init__()
        if controller not in (ControllerName.mpc, ControllerName.pd):
            raise ValueError(f"controller must be mpc or pd (the ones with a ZCBF), not {controller!r}")
        self.cfg = config if config is not None else load_config(overrides=list(overrides))
        self.controller_name = str(controller)
        self.worlds = _worlds(worlds)
        self.bounds = params.alpha_bounds(self.cfg, self.controller_name)
        self.normalisation = params.state_normalisation(self.cfg, self.controller_name)
        self._normaliser = StateNormaliser(self.normalisation, STATE_DIM)  # built once: it is torch buffers
        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self.observation_space = spaces.Box(-1.0, 1.0, shape=(STATE_DIM,), dtype=np.float32)
        self.runner = EpisodeRunner(functools.partial(params.episode_params, self.cfg))
        self.episode_result: EpisodeResult | None = None
        self._loop: EpisodeLoop | None = None
        self._now: Observation | None = None
        self._source: IntegratedAlpha | None = None
        self._world: World | None = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None,
              ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self._abandon()
        world = (options or {}).get("world") or self.worlds[int(self.np_random.integers(len(self.worlds)))]
        spec = EpisodeSpec(world=world, controller=self.controller_name, cbf=CbfMode.sac,
                           seed=int(self.np_random.integers(2**31 - 1)))
        self._source, self._world = IntegratedAlpha(self.bounds), world
        self._loop = EpisodeLoop(self.runner, spec, params.make_controller(self.controller_name, self.cfg),
                                 self._source)
        self.episode_result = None
        try:
            self._now = self._loop.begin()
        except BaseException:
            self._abandon()
            raise
        return self._observation(self._now), self._info(self._now, None, None, None)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._loop is None or self._now is None or self._source is None or not self._loop.running:
            raise RuntimeError("call reset() before step() (and after an episode ends)")
        loop, now = self._loop, self._now
        unit = float(np.clip(np.asarray(action, dtype=np.float64).reshape(-1)[0], -1.0, 1.0))
        try:
            decision = self._source.apply(unit, loop.dt)
            step = loop.control(now, decision)
            cycle = loop.record(now, decision, step, loop.step(step))
        except BaseException:
            self._abandon()
            raise
        self._now = cycle.observation
        outcome = None if loop.running else cycle.status.value
        terminated = outcome in TERMINAL_OUTCOMES
        truncated = outcome == Outcome.timeout
        if outcome is not None:
            self.episode_result = loop.finish()
            self._loop = None
        info = self._info(cycle.observation, outcome, decision.alpha_dot, step)
        return self._observation(cycle.observation), float(cycle.reward), terminated, truncated, info

    def close(self) -> None:
        self._abandon()
        self.runner.close()

    # --------------------------------------------------------------------------------------------- helpers
    def _observation(self, now: Observation) -> np.ndarray:
        with torch.no_grad():
            scaled = self._normaliser(torch.as_tensor(now.state.as_array(), dtype=torch.float32)).numpy()
        return np.clip(scaled, -1.0, 1.0).astype(np.float32)

    def _info(self, now: Observation, outcome: str | None, alpha_dot: float | None,
              step: ControlStep | None) -> dict[str, Any]:
        collided = outcome == Outcome.collision
        return {
            "cost": float(collided or now.p.h < 0.0), "collision": collided, "h": float(now.p.h),
            "alpha": float(now.state.alpha), "alpha_dot": 0.0 if alpha_dot is None else float(alpha_dot),
            "outcome": outcome,
            "intervened": bool(step is not None and step.intervened),
            "infeasible": bool(step is not None and step.infeasible),
            "fallback": bool(step is not None and step.fallback),
            "world": None if self._world is None else self._world.key,
            "state": now.state.as_array(),
        }

    def _abandon(self) -> None:
        """Drop an episode that has not ended (its simulator is released)."""
        if self._loop is not None and self._loop.running:
            self._loop.abort()
        self._loop = None


def _worlds(worlds: str | Sequence[World]) -> list[World]:
    """The worlds to draw from: a spec of the project's own worlds (either family: `val`, `dynamic:train`), or
    World objects."""
    if isinstance(worlds, str):
        set_name, selector = worldset.parse_world_spec(worlds)
        if worldset.project_family(set_name) is None:
            raise ValueError(f"only the project's own sets ({', '.join(worldset.PROJECT_SETS)}) are read from a "
                             f"spec; pass World objects for {set_name!r}")
        chosen = worldset.select_worlds(worldset.load_project_set(set_name), worldset.project_split(), selector)
    else:
        chosen = list(worlds)
    if not chosen:
        raise ValueError("no worlds to draw from")
    return chosen
