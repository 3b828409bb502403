"""The typed config: defaults resolve, and every bad value is a one-line error naming key and source."""

from __future__ import annotations

from pathlib import Path

import pytest

from cbfsac_cli.config import load_config, parse_set
from cbfsac_cli.errors import ConfigError
from cbfsac_cli.rl.alpha_update import initial_alpha
from cbfsac_cli.runtime import params
from cbfsac_cli.runtime.episode.alpha_sources import IntegratedAlpha


def test_defaults_hold_the_papers_values() -> None:
    cfg = load_config()
    assert (cfg.robot.length, cfg.robot.width, cfg.robot.height, cfg.robot.mass) == (0.508, 0.430, 0.250, 17.0)
    assert cfg.robot.r_v == 0.333 and cfg.robot.v_max == 2.0 and cfg.robot.a_max == 3.0
    assert cfg.robot.omega_max == 1.8
    assert (cfg.sensor.fov_deg, cfg.sensor.beams, cfg.sensor.range_min, cfg.sensor.range_max) == (270, 720, 0.1, 30)
    assert cfg.rates.control_hz == 10.0
    # The stopping form's bounds are re-derived from the sweeps (docs/barrier-forms.md), not the paper's values
    # for its own h; what the paper fixes is their meaning and alpha(0) = alpha_max.
    assert cfg.zcbf.form == "stopping" and cfg.zcbf.a_brake < cfg.robot.a_max
    assert cfg.zcbf.mpc.alpha_max * cfg.mpc.dt <= 1.0 and cfg.mpc.barrier_form == "discrete"
    assert cfg.zcbf.mpc.alpha_min <= cfg.zcbf.mpc.alpha_const <= cfg.zcbf.mpc.alpha_max
    assert cfg.zcbf.pd.alpha_min <= cfg.zcbf.pd.alpha_const <= cfg.zcbf.pd.alpha_max
    for controller in ("mpc", "pd"):  # alpha(0) = alpha_max, the paper's start, is the SAC source's every episode
        bounds = params.alpha_bounds(cfg, controller)
        assert IntegratedAlpha(bounds).reset() == initial_alpha(bounds) == bounds.alpha_max
    assert cfg.planner.profile == "agile" and cfg.planner.agile.proximity_cost == 0.0
    assert cfg.planner.agile.v_ref == cfg.robot.v_max and cfg.planner.agile.inflation < cfg.robot.r_v
    assert 0 < cfg.zcbf.d1 * cfg.robot.v_max < 1
    assert (cfg.mpc.horizon, cfg.mpc.dt) == (15, 0.1)
    assert cfg.sac.hidden == [256, 256] and cfg.sac.lr == 3e-4 and cfg.sac.gamma == 0.99
    assert (cfg.sac.tau, cfg.sac.batch_size, cfg.sac.replay_capacity) == (0.005, 512, 50_000)
    assert cfg.sac.updates_per_episode == 500 and cfg.sac.target_entropy == -1.0
    r = cfg.reward
    # the paper's weights; the collision reward (no number in the paper) and the terms' forms are ours,
    # configs/paper.toml restores the paper's forms (test_a_shipped_overlay_is_reachable_by_name)
    assert (r.mu_d, r.mu_rho, r.mu_r, r.mu_b, r.mu_h) == (5, 12, 0.1, 20, 10) and r.collision < 0
    e = cfg.episode
    assert (e.start_x, e.start_y, e.goal_distance, e.success_radius, e.timeout_s) == (-2.25, 3.0, 10, 1, 100)


def test_robot_overlay_changes_limits_only() -> None:
    spot = load_config(robot="spot")
    assert spot.robot.name == "spot" and spot.robot.v_max < 2.0 and spot.robot.omega_max < 1.8
    assert spot.robot.r_v == load_config().robot.r_v


def test_unknown_robot_lists_known_ones() -> None:
    with pytest.raises(ConfigError, match="unknown robot profile.*jackal.*spot"):
        load_config(robot="hovercraft")


def test_set_overrides_and_types() -> None:
    cfg = load_config(overrides=["sac.lr=1e-4", "mpc.q=[1, 1, 1, 1, 1, 1]", "robot.name=bot"])
    assert cfg.sac.lr == 1e-4 and cfg.mpc.q == [1.0] * 6 and cfg.robot.name == "bot"


def test_overlay_file_later_wins(tmp_path: Path) -> None:
    a, b = tmp_path / "a.toml", tmp_path / "b.toml"
    a.write_text("[sac]\nlr = 1e-3\nbatch_size = 64\n")
    b.write_text("[sac]\nlr = 2e-3\n")
    cfg = load_config([a, b], ["sac.batch_size=32"])
    assert (cfg.sac.lr, cfg.sac.batch_size) == (2e-3, 32)


@pytest.mark.parametrize(
    ("body", "expected"),
    [
        ("[sac]\nlrr = 1\n", r"bad\.toml: unknown key 'sac\.lrr' \(did you mean 'lr'\?\)"),
        ("[sac]\nlr = 'fast'\n", r"bad\.toml: 'sac\.lr': Input should be a valid number \(got 'fast'\)"),
        ("[sac]\ngamma = 1.5\n", r"bad\.toml: 'sac\.gamma': Input should be less than or equal to 1"),
        ("[robot]\nv_min = 5.0\n", r"bad\.toml: 'robot': v_min \(5\.0\) must be below v_max"),
        ("[zcbf]\nform = 'paper'\nd1 = 0.6\n", r"bad\.toml: zcbf\.d1 \* robot\.v_max = 1\.2 must be < 1"),
        ("[zcbf]\na_brake = 3.0\n", r"bad\.toml: zcbf\.a_brake \(3\.0\) must be below robot\.a_max"),
        ("[sac]\nbatch_size = 2.5\n", r"bad\.toml: 'sac\.batch_size': Input should be a valid integer"),
        ("[robots]\nx = 1\n", r"bad\.toml: unknown key 'robots' \(did you mean 'robot'\?\)"),
        ("[sac\n", r"bad\.toml is not valid TOML"),
    ],
)
def test_bad_file_names_key_file_and_expectation(tmp_path: Path, body: str, expected: str) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(body)
    with pytest.raises(ConfigError, match=expected) as info:
        load_config([bad])
    assert "\n" not in str(info.value)
    assert info.value.exit_code == 2


def test_bad_set_names_the_override() -> None:
    expected = r"--set zcbf\.mpc\.alpha_max=20: zcbf\.mpc\.alpha_max \* mpc\.dt must be <= 1"
    with pytest.raises(ConfigError, match=expected):
        load_config(overrides=["mpc.barrier_form=discrete", "zcbf.mpc.alpha_max=20"])
    with pytest.raises(ConfigError, match=r"--set zcbf\.mpc\.alpha_min=9\.0: 'zcbf\.mpc': alpha_min"):
        load_config(overrides=["zcbf.mpc.alpha_min=9.0"])
    with pytest.raises(ConfigError, match="expected key.path=value"):
        parse_set("nonsense")


def test_missing_file() -> None:
    with pytest.raises(ConfigError, match="not found"):
        load_config([Path("/definitely/not/here.toml")])


def test_a_cap_on_the_shaped_distance_term_is_refused() -> None:
    with pytest.raises(ConfigError, match="d_o_cap caps the level d_o term"):
        load_config(overrides=["reward.d_o_cap=0.5"])
    assert load_config(overrides=["reward.d_o_cap=0.5", "reward.d_o_form=level"]).reward.d_o_cap == 0.5


def test_a_shipped_overlay_is_reachable_by_name() -> None:
    """`--config paper` is the shipped configs/paper.toml (the paper's state and reward) wherever cbfsac runs;
    the defaults depart from it only in the values it sets."""
    paper, default = load_config([Path("paper")]), load_config()
    assert (paper.reward.progress, paper.reward.d_o_cap, paper.reward.psi_input) == ("trajectory", 0.0, "applied")
    assert (paper.reward.d_o_form, paper.reward.goal, paper.reward.time_cost) == ("level", 0.0, 0.0)
    assert (default.reward.d_o_form, default.reward.goal > 0, default.reward.time_cost > 0) == ("shaped", True, True)
    assert paper.reward.collision == -100.0 and default.reward.collision < paper.reward.collision
    assert paper.sac.relative_bearing is False
    assert paper.zcbf.mpc.alpha_dot_max == 1.8 and paper.zcbf.pd.alpha_dot_max == 1.4
    assert paper.zcbf.mpc.alpha_min == default.zcbf.mpc.alpha_min  # the barrier stays ours
    with pytest.raises(ConfigError, match="not found"):
        load_config([Path("no-such-overlay")])


def test_an_eval_runs_alpha_label_is_the_constant_or_the_source() -> None:
    config = {"zcbf": {"pd": {"alpha_const": 1.5}}}

    def row(cbf: str, alpha: float | None = None, version: int | None = None) -> dict:
        return {"controller": "pd", "cbf": cbf, "robot": "jackal", "alpha": alpha, "policy_version": version}

    assert params.run_alpha([row("const", 0.1)], config) == "0.1"
    assert params.run_alpha([row("const")], config) == "1.5"  # the config's constant where the row gave none
    assert [params.run_alpha([row(m)], config) for m in ("none", "schedule", "sac")] == ["none", "schedule", "sac"]
    assert params.run_alpha([row("sac", version=4)], config) == "sac v4"
    assert params.run_alpha([row("none"), row("const")], config) is None  # a matrix: each episode records its own
