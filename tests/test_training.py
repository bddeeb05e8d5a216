"""End-to-end training through the Hydra entry point: learning on an easy setting, and resume."""
from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest
import torch
from omegaconf import OmegaConf

from losses.networks import make_actor_critic
from pipeline.runs.runner import deploy_trained

pytestmark = pytest.mark.slow  # starts training or ROS processes



def train(*overrides, timeout=600):
    out = subprocess.run([sys.executable, "-m", "pipeline.train", *overrides], capture_output=True, text=True,
                         timeout=timeout)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    return out


def test_short_training_learns_to_beat_a_slow_base_controller(tmp_path):
    """Easy setting: PP at 60 % of the planned speed, a small steering residual and at most 1 m/s more speed
    (which stays under the grip-planned speed: a policy that learns to slide past it, as +2 m/s allows, drives
    fast but trips the heading filter in most deployment laps on some seeds). Three minutes of
    driving are enough for the residual policy to learn to add speed where it can: through the
    deployment protocol (its clean laps' t_mean; an occasional clipped corner is recovered from) it is
    much faster than the base controller and than the untrained policy."""
    overrides = ["controller=pp", "controller.speed_scale=0.6", "rl.steer_residual=0.05",
                 "rl.speed_residual=[-0.5,1.0]", "minutes=3",
                 "deploy_cfg.clean_laps=3", "deploy_cfg.max_laps=10"]
    train(*overrides, f"hydra.run.dir={tmp_path}")
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["train"]["updates"] > 1000 and s["train"]["env_steps"] > 500
    assert 2.9 < s["train"]["minutes_driven"] < 3.3
    assert s["baseline"]["complete"]
    trained = json.loads((tmp_path / "deploy" / "summary.json").read_text())
    why = (s["train"], (tmp_path / "deploy" / "laps.csv").read_text())
    assert trained["complete"], why  # 3 clean laps within 10
    assert trained["t_mean"] < 0.85 * s["baseline"]["t_mean"], (s["baseline"]["t_mean"], *why)
    for png in ("lap_time_vs_wall_time.png", "deploy/trajectory.png", "deploy/time_delta.png", "deploy/lap_times.png"):
        assert (tmp_path / png).is_file()
    # the same deployment with the untrained policy (its initial weights) is clearly slower
    cfg = OmegaConf.to_container(OmegaConf.load(tmp_path / "config.yaml"), resolve=True)
    torch.manual_seed(cfg["seed"])
    actor, _ = make_actor_critic(129, 2, tuple(cfg["sac"]["hidden"]))
    untrained = tmp_path / "untrained"
    untrained.mkdir()
    torch.save({"actor": actor.state_dict()}, untrained / "checkpoint.pt")
    deploy_trained(cfg, untrained, untrained / "checkpoint.pt", None)
    before = json.loads((untrained / "deploy" / "summary.json").read_text())
    assert before["complete"]
    assert trained["t_mean"] < 0.95 * before["t_mean"], (before["t_mean"], *why)


def test_resume_continues_counters_buffer_and_curricula(tmp_path):
    train("minutes=0.5", "deploy=false", "baseline=false", "sac.warmup_frames=64", "sac.batch_size=64",
          f"hydra.run.dir={tmp_path}")
    first = torch.load(tmp_path / "learner" / "checkpoint.pt", weights_only=False)["counters"]
    driven = json.loads((tmp_path / "curricula.json").read_text())["driven_s"]
    buffer_len = json.loads((tmp_path / "learner" / "summary.json").read_text())["buffer_len"]
    # every RL step is a transition (a few are still held back by HDRA / n-step at the end)
    assert 29.0 < driven < 35.0 and 30 < buffer_len <= first["env_steps"] <= buffer_len + 10
    assert "acting on SimCar: residual mode, base MAPController" in (tmp_path / "acting.log").read_text()
    train(f"resume={tmp_path}", "minutes=0.5", "deploy=false", "baseline=false", f"hydra.run.dir={tmp_path / 'hydra'}")
    second = torch.load(tmp_path / "learner" / "checkpoint.pt", weights_only=False)["counters"]
    assert second["env_steps"] > first["env_steps"] and second["updates"] > first["updates"]
    assert 59.0 < json.loads((tmp_path / "curricula.json").read_text())["driven_s"] < 66.0
    # the buffer grew by the second run's transitions instead of starting again from empty
    added = second["env_steps"] - first["env_steps"]
    assert added > 30
    assert json.loads((tmp_path / "learner" / "summary.json").read_text())["buffer_len"] >= buffer_len + added - 10


def test_resume_of_a_directory_that_is_not_a_run_is_a_clear_error(tmp_path):
    out = subprocess.run([sys.executable, "-m", "pipeline.train", f"resume={tmp_path}",
                          f"hydra.run.dir={tmp_path / 'hydra'}"], capture_output=True,
                         text=True, timeout=120)
    assert out.returncode != 0 and "is not a training run directory" in out.stdout + out.stderr


def test_the_policy_is_deployed_at_the_minutes_of_driving_asked_for(tmp_path):
    """``deploy_at_min``: the policy the run had after 0.4 min of driving is kept and deployed after training,
    beside the final one, and recorded in summary.json; a minute beyond the run's driving is no deployment."""
    train("minutes=1", "deploy_at_min=[0.4,5]", "baseline=false", "deploy_cfg.clean_laps=1", "deploy_cfg.max_laps=2",
          "sac.warmup_frames=64", "sac.batch_size=64", f"hydra.run.dir={tmp_path}")
    summary = json.loads((tmp_path / "summary.json").read_text())
    [snap] = summary["snapshots"]
    assert (snap["minutes"], snap["dir"]) == (0.4, "deploy_0.4min") and 24.0 <= snap["driven_s"] < 40.0
    assert json.loads((tmp_path / "deploy_0.4min" / "summary.json").read_text())["n_laps"] == snap["n_laps"] >= 1
    early = torch.load(tmp_path / "learner" / "policy_0.4min.pt", weights_only=False)
    final = torch.load(tmp_path / "learner" / "checkpoint.pt", weights_only=False)
    # an earlier policy than the final one ... (possibly still the initial one: recoveries add driving time without
    # waiting for the trainer, so on a loaded machine 0.4 min can pass before the trainer's first update)
    assert 0 <= early["updates"] < final["counters"]["updates"]
    assert early["actor"].keys() == final["actor"].keys()
    assert any(not torch.equal(early["actor"][k], final["actor"][k]) for k in early["actor"])  # ... with its own weights
    assert early["curricula"]["driven_s"] <= snap["driven_s"]  # deployed with the curricula it had then
    assert not (tmp_path / "learner" / "policy_5min.pt").exists() and (tmp_path / "deploy").is_dir()


def test_init_from_starts_a_fresh_run_from_a_checkpoints_networks(tmp_path):
    """``init_from=<checkpoint>``: the actor, critics and entropy coefficient come from it, the optimizer,
    counters and buffer start fresh; a checkpoint whose networks do not fit is one line, exit 2. And
    ``pipeline.evaluate policy=<run>`` deploys the trained policy on another track and tires."""
    first, second = tmp_path / "first", tmp_path / "second"
    small = ("deploy=false", "baseline=false", "sac.warmup_frames=64", "sac.batch_size=64")
    train("minutes=0.5", *small, f"hydra.run.dir={first}")
    saved = torch.load(first / "learner" / "checkpoint.pt", weights_only=False)
    alpha = 0.2  # a distinctive entropy coefficient (sac.alpha_init is 1): the checkpoint's, edited
    saved["loss"]["log_alpha"].fill_(math.log(alpha))
    ckpt = tmp_path / "init.pt"
    torch.save(saved, ckpt)
    out = train("minutes=0.5", *small, f"init_from={ckpt}", f"hydra.run.dir={second}")
    assert "networks and entropy coefficient from" in out.stdout + out.stderr
    new = torch.load(second / "learner" / "checkpoint.pt", weights_only=False)
    # the entropy coefficient went on from 0.2: from sac.alpha_init (1) the first run's 0.5 min ended at ~0.96
    assert float(new["log_alpha"].exp()) < 0.5
    buffer_len = json.loads((second / "learner" / "summary.json").read_text())["buffer_len"]
    # counters and buffer fresh: this run's steps only (restored counters would add the first run's)
    assert 30 < buffer_len <= new["counters"]["env_steps"] < saved["counters"]["env_steps"] + buffer_len
    steps = [float(s["step"]) for s in new["optimizer"]["optimizers"][0]["state"].values()]
    updates = new["counters"]["updates"]
    # a fresh optimizer: only this run's updates (none, with no state, where a loaded machine's trainer started late)
    assert steps[:1] == ([float(updates)] if updates else [])
    # the trained policy deployed zero-shot elsewhere: pipeline.evaluate policy=<run dir>
    out = subprocess.run([sys.executable, "-m", "pipeline.evaluate", f"policy={first}", "track=y_track", "tires=tpu",
                          "clean_laps=1", "max_laps=2", "deploy_safety=none", f"hydra.run.dir={tmp_path / 'eval'}"],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    deployed = json.loads((tmp_path / "eval" / "summary.json").read_text())
    assert (deployed["controller"], deployed["track"], deployed["tires"], deployed["safety"]) == (
        "RL-MAP", "y_track", "tpu", "none")  # trained with the heading filter, deployed without (deploy_safety)
    assert deployed["n_laps"] >= 1 and (tmp_path / "eval" / "laps.csv").is_file()
    bad = subprocess.run([sys.executable, "-m", "pipeline.train", f"init_from={ckpt}", "sac.hidden=[64,64]",
                          f"hydra.run.dir={tmp_path / 'bad'}"], capture_output=True, text=True, timeout=120)
    err = (bad.stdout + bad.stderr).strip().splitlines()
    assert bad.returncode == 2 and "its networks do not fit this run: hidden [256, 256] (this run: [64, 64])" in err[-1]
