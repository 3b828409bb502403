"""No controller reads the true pose: what reaches them is built from sim.env.Sensed (the pose estimate, the scan
placed at it), and the true pose only fills the trace's truth channels, the collisions and the scores."""

from __future__ import annotations

import dataclasses
import inspect

import numpy as np
import pytest
from test_episode_runner import empty_world

from cbfsac_cli.config import load_config
from cbfsac_cli.control import trackers as controllers
from cbfsac_cli.control.latency import CommandsInFlight
from cbfsac_cli.runtime.episode.loop import EpisodeLoop
from cbfsac_cli.runtime.execution.pool import EpisodeWorker, Job, WorkerSetup
from cbfsac_cli.sim.env import Sensed


def test_the_loop_perceives_only_what_the_robot_senses() -> None:
    assert inspect.signature(EpisodeLoop.perceive).parameters["sensed"].annotation in (Sensed, "Sensed")
    assert {f.name for f in dataclasses.fields(Sensed)} == {"estimate", "scan", "time", "goal"}


@pytest.mark.parametrize("controller, cls", [("pd", controllers.PDController), ("mpc", controllers.MPCController)])
def test_controllers_act_on_the_estimate_not_the_truth(monkeypatch: pytest.MonkeyPatch, controller: str,
                                                       cls: type) -> None:
    seen: list[np.ndarray] = []
    act = cls.act

    def recording(self, p, u_nominal, alpha):  # type: ignore[no-untyped-def]
        seen.append(p.x.copy())
        return act(self, p, u_nominal, alpha)

    monkeypatch.setattr(cls, "act", recording)
    # a gyro bias large enough to make the estimate visibly wrong within the episode
    cfg = load_config(overrides=["episode.timeout_s=8.0", "odometry.gyro_bias=0.02"])
    result = EpisodeWorker(WorkerSetup.of(cfg)).run(Job(world=empty_world(), controller=controller, cbf="const",
                                                        trial=0, seed=3, alpha=1.0))
    trace = result.trace
    acted = np.array(seen)
    estimate = np.column_stack([trace["x_est"], trace["y_est"], trace["theta_est"], trace["v_est"]])
    truth = np.column_stack([trace["x"], trace["y"], trace["theta"], trace["v"]])
    n = min(len(acted), len(estimate))
    assert n > 20
    # what they act on is the estimate moved on by the commands in flight (robot.latency_s), and nothing else
    flight = CommandsInFlight(cfg.robot.latency_s, cfg.rates.control_dt, cfg.robot.a_max)
    for k in range(n):
        if k:
            a = float(np.clip(trace["a_cmd"][k - 1], -cfg.robot.a_max, cfg.robot.a_max))
            omega = float(np.clip(trace["omega_cmd"][k - 1], -cfg.robot.omega_max, cfg.robot.omega_max))
            v_cmd = float(np.clip(acted[k - 1][3] + a * cfg.rates.control_dt, cfg.robot.v_min, cfg.robot.v_max))
            flight.send(float(trace["t"][k - 1]), v_cmd, omega)
        np.testing.assert_allclose(acted[k], flight.arrival(estimate[k], float(trace["t"][k])), rtol=0, atol=1e-12)
    assert not np.allclose(acted[1:n], estimate[1:n])  # the latency is compensated, not ignored
    assert np.abs(acted[n // 2:n, :2] - truth[n // 2:n, :2]).max() > 0.01  # the estimate has drifted off the truth
    assert result.meta["extra"]["pose_error"] > 0.01
