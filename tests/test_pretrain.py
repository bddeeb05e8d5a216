"""Pretraining a generalist policy (pipeline.pretrain): a new track and car every episode that the
controllers do not know, each worker's transitions through their own n-step windows, and a tiny run
whose checkpoint resumes, exports, starts an on-board run and deploys zero-shot."""
from __future__ import annotations

import json
import subprocess
import sys
from functools import cache
from pathlib import Path

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from collectors.buffer import StreamWriter, load_prior, make_replay_buffer, make_write_transforms
from envs.world import ConfigError, make_tires
from pipeline.learner.checkpoint import load_checkpoint
from pipeline.learner.trainer import build_learner
from pipeline.runs.runner import learner_config
from pipeline.runs.validate import check_init_from
from rl_env.domains import DomainRandomisedEnv, DomainRanges, track_pool
from rl_env.factory import default_config, rl_config

ROOT = Path(__file__).resolve().parents[1]

SMALL = ["pretrain.tracks.generated=2", "pretrain.tracks.lengths=[40,80]", "sac.buffer_size=20000"]


@cache
def small_pool() -> tuple:
    return tuple(track_pool(3, 500, (40.0, 80.0)))


def test_every_episode_draws_another_track_and_a_car_that_the_controllers_do_not_know():
    cfg = default_config()
    ranges = DomainRanges(mu_scale=(0.8, 0.9), tire_stiffness=(1.1, 1.2), mass=(0.9, 0.95))
    env = DomainRandomisedEnv(cfg, list(small_pool()), ranges, episode_s=2.0, seed=3)
    nominal = make_tires(cfg["tires"])
    seen = set()
    for _ in range(6):
        env.reset()
        d, inner = env.domain, env.env
        seen.add(d.track)
        assert 0.8 <= d.mu_scale <= 0.9 and inner.car.effects.mu_scale == pytest.approx(d.mu_scale)
        assert inner.car.tires.front.B == pytest.approx(nominal.front.B * d.tire_stiffness)  # the car's tires ...
        assert inner.car.vehicle.m == pytest.approx(cfg["env"]["vehicle"]["m"] * d.mass)
        assert inner.track is env._built[d.track]  # ... while the raceline was planned once, for the nominal tires
        assert inner.curricula is env.curricula  # the heading filter goes on across domains
    assert len(seen) >= 2
    env.reset()
    t0, hold = env.env.car.now(), np.array([0.0, -0.6], np.float32)  # no residual (speed -0.6 -> +0 m/s)
    for _ in range(100):
        _, _, terminated, truncated, info = env.step(hold)
        if terminated or truncated:
            break
    assert truncated and not terminated and 2.0 <= env.env.car.now() - t0 < 2.2  # episode_s of driving
    assert info["stream"] == 0


def frames(stream: int, start: int, n: int, reward: float) -> TensorDict:
    """``n`` transitions of one env in order: observation = step index, reward constant per stream."""
    obs = torch.arange(start, start + n, dtype=torch.float32)[:, None].repeat(1, 3)
    false = torch.zeros(n, 1, dtype=torch.bool)
    return TensorDict({"observation": obs, "action": torch.zeros(n, 2), "next": {
        "observation": obs + 1, "reward": torch.full((n, 1), reward), "done": false, "terminated": false,
        "truncated": false, "stream": torch.full((n,), stream)}}, batch_size=[n])


def test_each_workers_transitions_go_through_their_own_n_step_windows(tmp_path):
    """Two envs' batches written in turn: every stored 3-step return sums one env's rewards only, and its
    next observation is three steps of the same env ahead (a shared window would mix 1 and 100)."""
    rb = make_replay_buffer(1000, tmp_path / "buffer", None, batch_size=8)
    writer = StreamWriter(rb, lambda: make_write_transforms(None, n_steps=3, gamma=0.5))
    for k in range(4):
        for stream, reward in ((0, 1.0), (1, 100.0)):
            writer.extend(frames(stream, 1000 * stream + 10 * k, 10, reward))
    data = rb.storage.get(torch.arange(len(rb)))
    assert len(rb) >= 2 * 30
    rewards = data["next", "reward"].squeeze(-1)
    assert set(rewards.tolist()) <= {1.75, 175.0}  # 1 + 0.5 + 0.25 of one env
    assert torch.equal(data["next", "observation"], data["observation"] + 3)
    assert "stream" not in data["next"].keys()
    with pytest.raises(ValueError, match="one env's frames at a time"):
        writer.extend(torch.cat([frames(0, 0, 2, 1.0), frames(1, 0, 2, 1.0)]))


def test_a_log_spread_pool_has_as_many_short_circuits_as_long_ones():
    """pretrain.tracks.spread=log: lengths log-uniform in the range, so lab-sized circuits are not left to luck."""
    def lengths(spread):
        return np.array([t["length"] for t in track_pool(400, 1000, (30.0, 500.0), spread=spread)])
    log, uniform = lengths("log"), lengths("uniform")
    assert log.min() >= 30 and log.max() <= 500
    short, long_ = np.mean(log < 100), np.mean(log > 150)  # ln(100/30) : ln(500/150), both ~0.42 of ln(500/30)
    assert abs(short - long_) < 0.08 and np.mean(uniform < 100) < 0.2


def test_a_pool_draws_narrow_circuits_without_changing_its_lengths():
    """pretrain.tracks.width_scale: narrow lab-track widths in the pool; the lengths drawn for a seed stay the same."""
    narrow = track_pool(40, 1000, (30.0, 500.0), width_scale=(0.7, 1.0))
    plain_ = track_pool(40, 1000, (30.0, 500.0))
    assert [t["length"] for t in narrow] == [t["length"] for t in plain_]
    scales = np.array([t["width_scale"] for t in narrow])
    assert scales.min() >= 0.7 and scales.max() <= 1.0 and np.ptp(scales) > 0.2
    assert {t["width_scale"] for t in plain_} == {1.0}


def test_a_tight_cornered_pool_is_other_circuits_of_the_same_lengths_and_its_provenance_rebuilds_it():
    """pretrain.tracks.corners=tight: the same seeds and lengths under the lab-track corner rule, named apart from
    the standard circuits; a checkpoint's provenance (its config) rebuilds the pool it trained on."""
    from rl_env.domains import pool_of_config

    tight = track_pool(6, 1000, (30.0, 500.0), spread="log", corners="tight")
    plain_ = track_pool(6, 1000, (30.0, 500.0), spread="log")
    assert [t["length"] for t in tight] == [t["length"] for t in plain_]
    assert [t["name"] for t in tight] == [t["name"] + "_tight" for t in plain_]
    assert {t["corners"] for t in tight} == {"tight"} and {t["corners"] for t in plain_} == {"standard"}
    config = {"generated": 6, "seed": 1000, "lengths": [30, 500], "builtin": [], "spread": "log",
              "width_scale": [1.0, 1.0], "corners": "tight"}
    assert pool_of_config(config) == tight
    assert pool_of_config({k: v for k, v in config.items() if k != "corners"}) == plain_  # a provenance before it


def test_a_pool_of_both_corner_rules_holds_each_rules_pool_whole_and_its_provenance_rebuilds_it():
    """pretrain.tracks.corners=[standard,tight]: the standard pool (the shipped checkpoint's) and its tight twin,
    so a mixed checkpoint trains on every circuit the standard one did; a provenance's list rebuilds it."""
    from rl_env.domains import pool_of_config

    mixed = track_pool(4, 1000, (30.0, 500.0), spread="log", corners=["standard", "tight"])
    assert mixed == track_pool(4, 1000, (30.0, 500.0), spread="log") + track_pool(4, 1000, (30.0, 500.0), spread="log",
                                                                                   corners="tight")
    assert len({t["name"] for t in mixed}) == 8
    config = {"generated": 4, "seed": 1000, "lengths": [30, 500], "builtin": [], "spread": "log",
              "width_scale": [1.0, 1.0], "corners": ["standard", "tight"]}
    assert pool_of_config(config) == mixed


def test_a_ray_address_without_ray_is_one_line_with_the_install_command(monkeypatch):
    from collectors.parallel import make_parallel_collector

    monkeypatch.setitem(sys.modules, "ray", None)  # as if the [distributed] extra were not installed
    with pytest.raises(ConfigError, match=r"Ray is not installed; pip install -e \.\[distributed\]"):
        make_parallel_collector([], torch.nn.Linear(1, 1), 10, 100, ray={"address": "auto"})


@pytest.mark.parametrize("overrides, message", [
    (["pretrain.randomise.mu_scale=[1.1,0.9]"], "pretrain.randomise.mu_scale=[1.1, 0.9]: must be ordered"),
    (["pretrain.tracks.generated=0"], "pretrain.tracks.generated=0: needs > 0 with no pretrain.tracks.builtin"),
    (["pretrain.tracks.builtin=[monza]"], "pretrain.tracks.builtin=[monza]: must be a list of built-in tracks"),
    (["pretrain.tracks.lengths=[10,80]"], "pretrain.tracks.lengths=[10, 80]: must be within [20, 2000] m"),
    (["pretrain.workers=0"], "pretrain.workers=0: must be >= 1"),
    (["pretrain.tracks.spread=even"], "pretrain.tracks.spread=even: must be one of uniform, log"),
    (["pretrain.tracks.width_scale=[0.3,1.0]"], "pretrain.tracks.width_scale=[0.3, 1.0]: must be within [0.5, 1.5]"),
    (["pretrain.tracks.corners=sharp"], "pretrain.tracks.corners=sharp: must be one of standard, tight"),
    (["pretrain.tracks.corners=[standard,sharp]"], "pretrain.tracks.corners=[standard, sharp]: must be one of standard"),
    (["pretrain.tracks.corners=[tight,tight]"], "or a list of distinct ones"),
    (["pretrain.tracks.corners=[]"], "pretrain.tracks.corners=[]: must be one of standard, tight, or a list"),
])
def test_bad_pretrain_config_is_one_line(overrides, message):
    from pipeline.runs.validate import validate_pretrain_config

    with pytest.raises(ConfigError) as e:
        validate_pretrain_config(default_config(overrides, name="pretrain"))
    assert message in str(e.value) and "\n" not in str(e.value)


def pretrain(*overrides, timeout=600):
    command = [sys.executable, "-m", "pipeline.pretrain", *SMALL, *overrides]
    out = subprocess.run(command, capture_output=True, text=True, timeout=timeout)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    return out


@pytest.mark.slow
def test_a_tiny_pretraining_run_resumes_exports_and_loads_into_an_on_board_learner(tmp_path):
    run, exported = tmp_path / "run", tmp_path / "pretrained" / "tiny.pt"
    pretrain("pretrain.env_steps=1200", "pretrain.checkpoint_every_steps=600", f"hydra.run.dir={run}")
    record = json.loads((run / "provenance.json").read_text())
    assert record["tracks"] == ["gen_s1000_57m", "gen_s1001_61m"] and record["held_out"] == ["c_track", "y_track"]
    assert set(record["width_scales"]) == set(record["tracks"]) and all(0.7 <= w <= 1.0 for w in record["width_scales"].values())
    assert record["env_steps"] >= 1200 and record["finished"] and record["collector"] == "MultiAsyncCollector"
    assert record["randomise"]["mu_scale"] == [0.85, 1.15] and "pretrain.env_steps=1200" in record["command"]
    first = torch.load(run / "learner" / "checkpoint.pt", weights_only=False)
    assert first["counters"]["updates"] == round(0.5 * first["counters"]["env_steps"])  # pretrain.utd
    # resumed to more env steps: counters, networks and buffer go on; exported without the optimizer
    pretrain(f"resume={run}", "pretrain.env_steps=1800", f"pretrain.export={exported}",
             f"hydra.run.dir={tmp_path / 'resume'}")
    state = torch.load(exported, weights_only=False)
    assert state["counters"]["env_steps"] >= 1800 and state["counters"]["updates"] > first["counters"]["updates"]
    assert "optimizer" not in state and state["provenance"]["env_steps"] == state["counters"]["env_steps"]
    assert json.loads(exported.with_suffix(".provenance.json").read_text())["tracks"] == record["tracks"]
    prior = load_prior(exported.with_suffix(".prior.pt"), obs_dim=rl_config(default_config()).obs_size)
    assert state["counters"]["env_steps"] - 2 * 2 * 13 <= len(prior[0]) <= state["counters"]["env_steps"]  # all of
    # a buffer under pretrain.export_prior rows (but what each worker's n-step and HDRA windows held at the end of
    # the first run and of the resumed one: up to 12 + 1 each)
    learner = json.loads((run / "provenance.json").read_text())
    assert learner["wall_s"] > record["wall_s"]  # the resumed run's wall time adds to the first's
    # an on-board run's learner starts from it as init_from= loads it (the train config's networks, the trainer's
    # load; a whole init_from run is tests/test_training.py's), and it deploys zero-shot on a held-out track
    board = default_config([f"init_from={exported}"])
    check_init_from(board)  # what pipeline.train checks of init_from=: a readable checkpoint whose networks fit
    actor, loss, _ = build_learner(learner_config(board))
    load_checkpoint(exported, actor=actor, loss=loss)
    for name, value in actor.state_dict().items():
        assert torch.equal(value, state["actor"][name]), name
    for name, value in loss.state_dict().items():  # critics, their targets and the entropy coefficient
        assert torch.equal(value, state["loss"][name]), name
    # pretraining goes on from it with init_from= (another pool or car); collecting only (pretrain.utd=0: how the
    # prior data of a shipped checkpoint is made), no update moves the networks, so they are the checkpoint's
    pretrain(f"init_from={exported}", "pretrain.env_steps=400", "pretrain.utd=0", f"hydra.run.dir={tmp_path / 'more'}")
    more = torch.load(tmp_path / "more" / "learner" / "checkpoint.pt", weights_only=False)
    assert more["counters"]["updates"] == 0 and torch.equal(more["log_alpha"], state["log_alpha"])
    assert all(torch.equal(v, state["actor"][k]) for k, v in more["actor"].items())
    assert json.loads((tmp_path / "more" / "provenance.json").read_text())["init_from"] == str(exported)
    out = subprocess.run([sys.executable, "-m", "pipeline.evaluate", f"policy={exported}", "track=y_track", "clean_laps=1",
                          "max_laps=2", f"hydra.run.dir={tmp_path / 'eval'}"], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert json.loads((tmp_path / "eval" / "summary.json").read_text())["n_laps"] >= 1


@pytest.mark.parametrize("shipped", sorted(p.name for p in (ROOT / "pretrained").glob("*.pt")
                                            if not p.name.endswith(".prior.pt")))
def test_a_shipped_checkpoint_loads_as_init_from_on_a_fresh_clone_and_its_provenance_rebuilds_its_pool(shipped):
    """pretrained/*.pt: what ``pipeline.train init_from=pretrained/<it>`` loads (the default networks fit), and a
    provenance whose config rebuilds the very circuits it names (so ``pipeline.coverage`` reports its real pool)."""
    from rl_env.domains import pool_of_config

    path = ROOT / "pretrained" / shipped
    board = default_config([f"init_from={path}"])
    check_init_from(board)
    actor, loss, _ = build_learner(learner_config(board))
    load_checkpoint(path, actor=actor, loss=loss)
    record = json.loads(path.with_suffix(".provenance.json").read_text())
    assert [t["name"] for t in pool_of_config(record["config"]["pretrain"]["tracks"])] == record["tracks"]


@pytest.mark.slow
def test_the_ray_path_pretrains_on_a_local_ray_instance(tmp_path):
    """``pretrain.ray.address=local``: TorchRL's RayCollector on a Ray instance on loopback (run the tests in
    scripts/netns.sh); skipped without the [distributed] extra."""
    pytest.importorskip("ray", reason="the [distributed] extra is not installed (pip install -e .[distributed])")
    pretrain("pretrain.ray.address=local", "pretrain.ray.num_cpus=3", "pretrain.env_steps=800",
             f"hydra.run.dir={tmp_path}", timeout=900)
    record = json.loads((tmp_path / "provenance.json").read_text())
    assert record["collector"] == "RayCollector" and record["env_steps"] >= 800 and record["updates"] >= 400
