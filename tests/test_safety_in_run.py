"""The safety filter in a run (``safety=none|heading|model``): an unsafe residual is replaced before it drives,
logged as a ``safety`` event, and the transition stores the proposed action with a penalty (the default) or
the executed one; ``safety=none`` has no heading filter; the deployment's setting follows ``deploy_cfg.safety``."""
from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from envs.sim import dynamics as dyn
from envs.world import ConfigError
from pipeline.evaluate import safety_settings, with_safety_settings
from pipeline.runs.config import deployment_safety, safety_modes
from rl_env.env import EventLog
from rl_env.factory import default_config, group_config, make_rl_env

UNSAFE = np.array([-1.0, 1.0], np.float32)  # full right steering residual, +2 m/s: off the C-track within a second
GENEROUS = "safety.budget_ms=1000"  # a loaded test machine must not time the filter out


def drive(overrides: list[str], tmp_path, steps: int = 40, action=UNSAFE):
    """A fresh env of the config, reset, then ``steps`` RL steps of ``action``: the env and each step's info, reward."""
    env = make_rl_env(default_config(overrides), seed=0, events=tmp_path / "events.csv")
    env.reset(seed=0)
    out = []
    for _ in range(steps):
        _, reward, terminated, _, info = env.step(action)
        out.append((info, reward))
        if terminated:
            env.reset()
    return env, out


def events(tmp_path) -> list[dict]:
    return list(csv.DictReader(open(tmp_path / "events.csv")))


def test_the_filter_keeps_the_car_on_the_track_and_logs_what_it_changed(tmp_path):
    (tmp_path / "h").mkdir()
    (tmp_path / "m").mkdir()
    _, heading = drive(["safety=heading"], tmp_path / "h")
    env, model = drive(["safety=model", GENEROUS, "safety.action=executed"], tmp_path / "m")
    assert any(info["violation"] for info, _ in heading), "the unsafe action should leave the track unguarded"
    assert not any(info["violation"] for info, _ in model)
    intervened = [info for info, _ in model if info["safety"]]
    assert intervened and env.safety.interventions == len(intervened)
    rows = [e for e in events(tmp_path / "m") if e["event"] == "safety"]
    assert len(rows) == len(intervened)
    assert all(float(r["change_steer"]) + float(r["change_speed"]) > 0 for r in rows)
    # the transition stores what the car executed: a smaller residual than the proposed one
    for info in intervened:
        assert not np.allclose(info["stored_action"], UNSAFE)
    assert all(np.allclose(info["stored_action"], UNSAFE) for info, _ in model if not info["safety"])


def test_action_proposed_stores_the_policy_action_with_the_penalty(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    _, executed = drive(["safety=model", GENEROUS, "safety.action=executed", "safety.penalty=0"], tmp_path / "a",
                        steps=20)
    _, proposed = drive(["safety=model", GENEROUS, "safety.action=proposed", "safety.penalty=1.5"], tmp_path / "b",
                        steps=20)
    assert any(info["safety"] for info, _ in proposed)
    for (ie, re), (ip, rp) in zip(executed, proposed):  # the same seed drives the same (the filter is deterministic)
        assert ie["safety"] == ip["safety"]
        assert np.allclose(ip["stored_action"], UNSAFE)
        terminal = ie["violation"] or ie["heading_filter"]
        assert rp == pytest.approx(re - (1.5 if ip["safety"] and not terminal else 0.0), abs=1e-9)


HEADING_CASES = [("residual", "true", True), ("e2e", "true", True), ("residual", "false", False), ("e2e", "false", False),
                 ("residual", "null", False), ("e2e", "null", True)]  # null: saved before the default became true


@pytest.mark.parametrize("mode,heading,kept,margin", [case + (0.0,) for case in HEADING_CASES] +
                         [case + (0.05,) for case in HEADING_CASES if case[2]])  # a margin needs the limit kept
def test_safety_heading_hands_the_heading_filters_limit_to_the_filter(mode, heading, kept, margin):
    e2e = ["mode=e2e", "controller=none"] if mode == "e2e" else []
    env = make_rl_env(default_config(e2e + ["safety=model", GENEROUS, f"safety.heading={heading}",
                                            f"safety.heading_margin={margin}"]), seed=0)
    env.reset(seed=0)
    limits, filter_ = [], env.safety.filter

    def spy(*args, heading_limit=math.inf, **kwargs):
        limits.append(heading_limit)
        return filter_(*args, heading_limit=heading_limit, **kwargs)

    env.safety.filter = spy
    for _ in range(3):
        env.step(np.zeros(2, np.float32))
    assert limits == [env.curricula.psi_filter - margin if kept else math.inf] * 3


@pytest.mark.parametrize("safety,stops", [("heading", True), ("none", False)])
def test_safety_none_has_no_heading_filter(tmp_path, safety, stops):
    env = make_rl_env(default_config([f"safety={safety}"]), seed=0)
    env.reset(seed=0)
    for _ in range(10):
        env.step(np.zeros(2))
    env.car.x[dyn.PSI] += 0.7  # beyond the heading filter's pi/6, still inside the track
    _, _, terminated, _, info = env.step(np.zeros(2))
    assert info["heading_filter"] == stops and terminated == stops


@pytest.mark.parametrize("mode", ["residual", "e2e"])
def test_normalise_inverts_the_action_map(mode):
    cfg = default_config(["controller=none"] if mode == "e2e" else [])
    env = make_rl_env(cfg, seed=0)
    for a in np.random.default_rng(0).uniform(-1, 1, (20, 2)):
        assert np.allclose(env.normalise(env.command(a)), a, atol=1e-6)


def test_the_deployment_runs_with_deploy_cfg_safety():
    trained = default_config(["safety=model", "deploy_cfg.safety=heading"])
    assert deployment_safety(trained)["safety"]["name"] == "heading"
    assert safety_modes(trained) == {"train": "model", "deploy": "heading"}
    same = default_config(["safety=model"])
    assert deployment_safety(same) is same and safety_modes(same) == {"train": "model", "deploy": "model"}
    assert make_rl_env(deployment_safety(trained), seed=0).safety is None


def test_evaluate_sets_the_deployments_filter_from_the_command_line():
    trained = default_config(["deploy_cfg.safety=model"])  # trained with the heading filter, deployed with the model's
    deployed = with_safety_settings(trained, {"heading_margin": 0.05})
    assert make_rl_env(deployed, seed=0).safety_cfg.heading_margin == 0.05
    assert with_safety_settings(trained, {}) is trained
    # a setting typed on the command line is applied even where it equals model.yaml's, over the run's own
    no_limit = default_config(["safety=model", "safety.heading=false"])
    typed = safety_settings(group_config("safety", "model"), ["policy=run", "safety.heading=true"])
    assert typed == {"heading": True} and make_rl_env(with_safety_settings(no_limit, typed), seed=0)._safety_heading
    assert safety_settings(group_config("safety", "model"), ["policy=run", "deploy_safety=model"]) == {}
    # and one an experiment's config file sets away from model.yaml's (conf/zero_shot/pretrained_filter.yaml)
    arm = {**group_config("safety", "model"), "heading_margin": 0.05}
    assert safety_settings(arm, ["+zero_shot=pretrained_filter"]) == {"heading_margin": 0.05}
    with pytest.raises(ConfigError, match=r"^safety.heading_margin: this deployment has no model filter \(safety=heading\)"):
        with_safety_settings(default_config(), {"heading_margin": 0.05})


def test_the_zero_shot_deployment_arm_sets_a_checked_fallback_and_a_wider_heading_margin():
    """conf/zero_shot/pretrained_filter_longest_margin.yaml: the setting docs/generalist.md deploys a pretrained policy
    under reaches the deployment's filter (a residual MAP run trained with the heading filter)."""
    trained = default_config(["deploy_cfg.safety=model"])
    arm = {**group_config("safety", "model"), "heading_margin": 0.1, "last_resort": "longest"}
    settings = safety_settings(arm, ["+zero_shot=pretrained_filter_longest_margin"])
    assert settings == {"heading_margin": 0.1, "last_resort": "longest"}
    env = make_rl_env(with_safety_settings(trained, settings), seed=0)
    assert env.safety.longest and env.safety_cfg.heading_margin == 0.1
    assert not make_rl_env(deployment_safety(trained), seed=0).safety.longest  # model.yaml default: the fallback, unchecked


def test_a_resumed_events_file_keeps_its_columns(tmp_path):
    path = tmp_path / "events.csv"
    path.write_text("wall_time,sim_time,env_step,event,lap_time,clean,max_speed,psi_filter,alpha\n")
    EventLog(path).write(wall_time=1.0, event="safety", change_steer="0.1")
    rows = list(csv.reader(open(path)))
    assert len(rows[1]) == len(rows[0]) and rows[1][3] == "safety"
    assert math.isclose(float(rows[1][0]), 1.0)
