"""Sweeps as Hydra multiruns: the joblib launcher runs every job of a sweep into one sweep
directory, a failed job is recorded and does not stop the others, the report aggregates the runs;
a transfer run trains on one track and goes on on another in one call; the Slurm launcher config
is accepted by submitit as it is."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.utils import instantiate

import pipeline.train  # noqa: F401  (registers the ${parallel_runs:} resolver of the local launcher)
from pipeline.reporting.sweep_report import report
from pipeline.runs.stages import Battery, Deployment, plan
from rl_env.factory import CONF_DIR, group_config

# a few seconds of driving, and deployments cut short: one clean flying lap
TINY = ["minutes=0.2", "sac.warmup_frames=32", "sac.batch_size=32", "deploy_cfg.clean_laps=1", "deploy_cfg.max_laps=2"]


class Submitted(Exception):
    """Raised where the Slurm launcher would hand its jobs to sbatch."""


def train(*overrides, timeout=300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "pipeline.train", *overrides], capture_output=True, text=True,
                          timeout=timeout)


@pytest.mark.slow
def test_multirun_with_joblib_runs_every_job_and_reports_failures(tmp_path):
    """Four jobs, two at a time: the first two fail at once (resume of a directory that is not a run),
    the other two train; the sweep exits non-zero at its end, and the report has both seeds and the failures."""
    sweep = tmp_path / "sweep"
    out = train("-m", f"resume={tmp_path / 'nothing'},null", "seed=0,1", *TINY, f"hydra.sweep.dir={sweep}",
                "hydra.launcher.n_jobs=2")
    assert out.returncode != 0, "a sweep with failed jobs must not look successful"
    failures = sorted(sweep.glob("*/failure.json"))
    assert len(failures) == 2
    assert all("is not a training run directory" in json.loads(f.read_text())["message"] for f in failures)
    done = sorted(p.parent for p in sweep.glob("*/summary.json"))
    assert len(done) == 2, out.stdout[-3000:] + out.stderr[-3000:]
    for run in done:
        s = json.loads((run / "summary.json").read_text())
        assert s["status"] == "done" and s["train"]["env_steps"] > 0
        assert (run / "deploy" / "laps.csv").is_file() and (run / "baseline" / "laps.csv").is_file()
    md = report(sweep, tmp_path / "report")
    assert "4 runs: 2 done, 2 failed" in md
    for name in ("RL-MAP, seed 0", "RL-MAP, seed 1", "RL-MAP, combined", "MAP baseline"):
        assert f"| {name} |" in md
    assert md.count("| failed |") == 2


@pytest.mark.slow
def test_multirun_one_job_at_a_time_trains(tmp_path):
    """``n_jobs=1`` (the default on a 2-core machine) runs the jobs in the main process, whose start method is
    not the trainer's: the run must still start its processes and finish."""
    sweep = tmp_path / "sweep"
    out = train("-m", "seed=0", *TINY, f"hydra.sweep.dir={sweep}", "hydra.launcher.n_jobs=1")
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    (summary,) = sweep.glob("*/summary.json")
    s = json.loads(summary.read_text())
    assert s["status"] == "done" and s["train"]["env_steps"] > 0


@pytest.mark.slow
def test_transfer_trains_on_one_track_then_deploys_zero_shot_and_few_shot_on_the_other(tmp_path):
    out = train("transfer_track=y_track", "batteries=2", *TINY, f"hydra.run.dir={tmp_path}")
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    s = json.loads((tmp_path / "summary.json").read_text())
    assert [(b["number"], b["track"]) for b in s["batteries"]] == [(1, "c_track"), (2, "y_track")]
    assert s["batteries"][1]["env_steps"] > s["batteries"][0]["env_steps"]  # the second battery resumed the first
    assert 23.0 < s["batteries"][1]["driven_after_s"] < 28.0
    assert [(d["label"], d["track"], d["dir"]) for d in s["deployments"]] == [
        ("1 battery", "c_track", "deploy_1_battery"), ("zero-shot", "y_track", "deploy_zero_shot"),
        ("few-shot", "y_track", "deploy")]
    assert s["deployments"][1]["T_min"] == 0.0 and 0.1 < s["deployments"][2]["T_min"] < 0.3
    assert {(b["controller"], b["track"], b["dir"]) for b in s["baselines"]} == {
        ("map", "c_track", "baseline"), ("map", "y_track", "baseline_map_y_track")}
    assert s["baseline"]["track"] == "y_track" == s["policy"]["track"]
    for d in ("deploy_1_battery", "deploy_zero_shot", "deploy", "baseline_map_y_track"):
        assert (tmp_path / d / "laps.csv").is_file()
    md = report(tmp_path, tmp_path / "report")
    y = md.index("### y_track, turbo tires")
    assert "| RL-MAP (zero-shot) |" in md[y:] and "| RL-MAP (few-shot) |" in md[y:]


def test_plans_deploy_after_every_battery_and_transfer_after_the_first():
    e2e = plan("c_track", 3)
    assert [(type(s).__name__, getattr(s, "label", None), getattr(s, "dir", None)) for s in e2e] == [
        ("Battery", None, None), ("Deployment", "1 battery", "deploy_1_battery"),
        ("Battery", None, None), ("Deployment", "2 batteries", "deploy_2_batteries"),
        ("Battery", None, None), ("Deployment", "3 batteries", "deploy")]
    # resuming a transfer run: numbering goes on, on the transfer track, still few-shot
    assert plan("c_track", 1, history=("c_track", "y_track")) == [
        Battery(3, "y_track"), Deployment("few-shot, 2 batteries", "y_track", "deploy")]
    assert plan("c_track", 2, deploy=False) == [Battery(1, "c_track"), Battery(2, "c_track")]
    with pytest.raises(ValueError, match="fresh run"):
        plan("c_track", 1, "y_track", history=("c_track",))
    with pytest.raises(ValueError, match="not a built-in option"):
        group_config("track", "n_track")


@pytest.fixture
def composed():
    GlobalHydra.instance().clear()
    with initialize_config_dir(str(CONF_DIR), version_base="1.3"):
        yield lambda *overrides: compose("train", list(overrides), return_hydra_config=True)
    GlobalHydra.instance().clear()


def test_every_experiment_composes_and_sweeps_what_the_paper_does(composed):
    params = {name: composed(f"+experiment={name}").hydra.sweeper.params
              for name in ("controllers", "seeds", "transfer", "ablation", "tracks")}
    assert params["controllers"]["+variant"] == "rl_pp,rl_map,rl_ftg,e2e_3_batteries"
    assert params["seeds"] == {"+variant": "c_track_turbo,c_track_tpu,y_track_turbo", "seed": "0,1,2"}
    assert params["ablation"]["seed"] == "0,1,2,3,4"
    assert list(params["seeds"])[0] == list(params["ablation"])[0] == "seed"  # seeds outermost: partial sweeps stay whole
    e2e = composed("+variant=e2e_3_batteries", "+experiment=controllers")  # the order of the sweep's jobs
    assert (e2e.controller.name, e2e.batteries, e2e.minutes) == ("none", 3, 27.3)  # the paper's 82 min in all
    transfer = composed("+experiment=transfer", "seed=2")
    assert (transfer.track.name, transfer.transfer_track, transfer.batteries) == ("c_track", "y_track", 2)
    sync = composed("+variant=hdra_td3_sync", "+experiment=ablation")
    assert (sync.minutes, sync.deploy, sync.algo["async"], sync.algo.n_step, sync.algo.hdra) == (40.0, False, False, 3, True)
    assert sync.algo.utd == 1.07  # a third of the async update rate, as on the car
    assert composed("+experiment=tracks").hydra.sweeper.params == {"seed": "0,1,2",
                                                                    "+variant": "circuit_250,circuit_350,circuit_450"}
    long = composed("+variant=circuit_450", "+experiment=tracks")  # RL-MAP on a generated 450 m circuit
    assert (long.track.name, long.controller.name, long.minutes) == ("gen_s13_450m", "map", 20.0)
    assert composed("+experiment=safety").hydra.sweeper.params == {
        "+variant": "rl_map,mismatch,e2e_2_batteries,circuit_250_map", "seed": "0,1,2", "safety": "heading,model"}
    slippery = composed("+variant=mismatch", "safety=model", "+experiment=safety")  # models planned for more grip
    assert (slippery.env.effects.mu_scale, slippery.env.effects.actuation_delay, slippery.safety.delay) == (0.9, 0.04, 0.02)
    e2e_safe = composed("+variant=e2e_2_batteries", "safety=model", "+experiment=safety")
    assert (e2e_safe.controller.name, e2e_safe.batteries, e2e_safe.safety.name, e2e_safe.deploy_cfg.safety) == (
        "none", 2, "model", None)
    assert composed("+variant=circuit_250_map", "+experiment=safety").track.name == "gen_s11_250m"
    assert composed("+experiment=utd").hydra.sweeper.params == {"seed": "0,1,2", "algo.utd": "3.2,6.4,12.8"}
    fast = composed("+experiment=utd", "algo.utd=12.8")  # a 4x faster trainer; the policy deployed on the way too
    assert (fast.controller.name, fast.minutes, list(fast.deploy_at_min), fast.algo.utd) == ("map", 20.0, [5, 10], 12.8)
    tpu = composed("+variant=c_track_tpu", "+experiment=seeds")
    assert (tpu.track.name, tpu.tires.name, list(tpu.references)) == ("c_track", "tpu", ["mpc"])
    assert list(composed("+variant=c_track_tpu", "seed=2", "+experiment=seeds").references) == []  # MPC once per condition


# The paper's T column (minutes of training per condition, Tables 4-6); the ablation drives 40 min.
PAPER_T = {("controllers", "rl_map"): 20.4, ("controllers", "rl_pp"): 28.2, ("controllers", "rl_ftg"): 34.8,
           ("controllers", "e2e_3_batteries"): 27.3, ("seeds", "c_track_turbo"): 21.0, ("seeds", "c_track_tpu"): 33.1,
           ("seeds", "y_track_turbo"): 22.6, ("ablation", "td1_async"): 40.0}


@pytest.mark.parametrize("experiment,variant", sorted(PAPER_T))
def test_battery_lengths_follow_the_papers_T_and_minutes_overrides(composed, experiment, variant):
    assert composed(f"+variant={variant}", f"+experiment={experiment}").minutes == PAPER_T[experiment, variant]
    assert composed(f"+variant={variant}", f"+experiment={experiment}", "minutes=5").minutes == 5
    assert composed("+experiment=transfer").minutes == 20.3  # one length per run: the mean of 21.0 and 19.6
    assert composed().minutes == 20.0  # the default command: one 20-minute battery


def test_local_launcher_caps_parallel_runs_to_the_cores(composed):
    launcher = instantiate(composed("+experiment=seeds").hydra.launcher)
    assert type(launcher).__name__ == "JoblibLauncher"
    assert launcher.joblib["n_jobs"] == max(1, len(os.sched_getaffinity(0)) // 2)


def test_slurm_launcher_config_is_accepted_by_submitit(composed, tmp_path, monkeypatch):
    """The launcher is built from conf/hydra/launcher/slurm.yaml and submits the sweep's jobs up to
    the point where sbatch would run: submitit validates every resource and writes the batch script."""
    import submitit

    srun = tmp_path / "bin" / "srun"  # submitit only builds a Slurm executor where srun exists
    srun.parent.mkdir()
    srun.write_text("#!/bin/sh\nexit 1\n")
    srun.chmod(0o755)
    monkeypatch.setenv("PATH", f"{srun.parent}:{Path(sys.executable).parent}:/usr/bin:/bin")
    cfg = composed("+experiment=seeds", "hydra/launcher=slurm", f"hydra.sweep.dir={tmp_path / 'sweep'}")
    launcher = instantiate(cfg.hydra.launcher)
    assert type(launcher).__name__ == "SlurmLauncher"
    submitted = {}

    def map_array(executor, fn, *args):
        submitted["executor"], submitted["jobs"] = executor, list(zip(*args))
        raise Submitted  # no Slurm here

    monkeypatch.setattr(submitit.AutoExecutor, "map_array", map_array)
    launcher.setup(hydra_context=None, task_function=None, config=cfg)
    with pytest.raises(Submitted):
        launcher.launch([["+variant=c_track_turbo", "seed=0"], ["+variant=c_track_turbo", "seed=1"]], 0)
    assert len(submitted["jobs"]) == 2
    script = submitted["executor"]._executor._make_submission_file_text("python -m submitit.core._submit x", "uid")
    for line in ("#SBATCH --cpus-per-task=3", "#SBATCH --time=180", "#SBATCH --mem=8GB", "#SBATCH --nodes=1"):
        assert line in script, script


@pytest.mark.slow
def test_the_zero_shot_experiment_deploys_the_checkpoint_and_its_base_and_reports_them(tmp_path):
    """``pipeline.evaluate -m +experiment=generalist_zero_shot`` (cut to one held-out circuit, one tire set and a
    short protocol): the base, the checkpoint as trained and the checkpoint under the model filter with its heading
    margin, each one run; the report compares the two policy arms with the base."""
    sweep = tmp_path / "sweep"
    out = subprocess.run([sys.executable, "-m", "pipeline.evaluate", "-m", "+experiment=generalist_zero_shot",
                          "+heldout=gen_s4_60m", "tires=turbo", "clean_laps=1", "max_laps=2", f"hydra.sweep.dir={sweep}"],
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    arms = {p.parent.name: json.loads(p.read_text()) for p in sweep.glob("*/summary.json")}
    assert sorted(arms) == [f"gen_s4_60m_turbo_{a}" for a in ("map", "pretrained", "pretrained_filter")]
    base, plain, filtered = (arms[f"gen_s4_60m_turbo_{a}"] for a in ("map", "pretrained", "pretrained_filter"))
    assert base["controller"] == "map" and "policy" not in base and base["track"] == "gen_s4_60m"
    assert plain["policy"].endswith("pretrained/map_turbo.pt") and plain["safety"] == "heading"
    assert "safety_settings" not in plain
    assert filtered["safety"] == "model" and filtered["safety_settings"] == {"heading_margin": 0.05}
    md = report(sweep, tmp_path / "report")
    assert "Sweep: `python -m pipeline.evaluate -m +experiment=generalist_zero_shot" in md
    assert "| gen_s4_60m | turbo |" in md
    assert "**RL-MAP map_turbo.pt, safety=model heading_margin=0.05**" in md
    assert "**RL-MAP map_turbo.pt, safety=heading**" in md


def test_the_zero_shot_tracks_are_not_in_the_pretraining_pool():
    """conf/heldout/ (the tracks +experiment=generalist_zero_shot deploys on) holds none of the tracks pretraining
    drives on by default: neither its generated circuits' seeds nor its built-in tracks."""
    pool = yaml.safe_load((CONF_DIR / "pretrain.yaml").read_text())["pretrain"]["tracks"]
    seeds = range(pool["seed"], pool["seed"] + pool["generated"])
    held = [yaml.safe_load(f.read_text()) for f in sorted((CONF_DIR / "heldout").glob("*.yaml"))]
    assert len(held) == 7
    for h in held:
        (track,) = [d["override /track"] for d in h["defaults"]]
        if track == "generated":
            assert h["track"]["seed"] not in seeds
        else:
            assert track not in pool["builtin"]
