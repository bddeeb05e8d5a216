"""Bad input everywhere: every malformed track, raceline, tire or vehicle file and every bad config value
ends in one line that names the problem, before anything is spawned or any file of a run is changed.

Most cases call the library directly (``validate_train_config``, ``load_track``, ``load_tires``); the
``slow`` ones run ``python -m pipeline.train`` as a process and check what it leaves behind.
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from omegaconf import OmegaConf

from envs.sim import load_tires
from envs.tracks import TrackFileError, load_track, read_centerline
from envs.tracks.track import DATA_DIR
from envs.world import ConfigError
from pipeline.runs.validate import validate_train_config
from pipeline.train import one_line
from rl_env.factory import default_config

REPO = Path(__file__).resolve().parents[1]
HEADER = "# x_m, y_m, w_tr_right_m, w_tr_left_m"
ANGLES = np.linspace(0.0, 2.0 * np.pi, 60, endpoint=False)
CIRCLE = [f"{5 * np.cos(a):.4f},{5 * np.sin(a):.4f},1.0,1.0" for a in ANGLES]
RACELINE = (DATA_DIR / "c_track" / "raceline_turbo.csv").read_text().splitlines()
RL_HEADER = [ln for ln in RACELINE if ln.startswith("#")]
RL_ROWS = [ln for ln in RACELINE if ln and not ln.startswith("#")]
TIRES = (REPO / "conf" / "tires" / "turbo.yaml").read_text()


def centerline(*rows: str) -> str:
    return "\n".join([HEADER, *rows]) + "\n"


def raceline(rows: list[str]) -> str:
    return "\n".join([*RL_HEADER, *rows]) + "\n"


def rl_row(i: int, **changes) -> str:
    """Row ``i`` of the shipped raceline with some columns changed (s, x, y, psi, kappa, vx, ax)."""
    f = [v.strip() for v in RL_ROWS[i].split(";")]
    for k, v in changes.items():
        f["s x y psi kappa vx ax".split().index(k)] = str(v)
    return "; ".join(f)


def shifted(dx: float) -> list[str]:
    return [rl_row(i, x=float(RL_ROWS[i].split(";")[1]) + dx) for i in range(len(RL_ROWS))]


# (id, file text, keyword the message must contain); each is a centreline given as track=custom
CENTERLINES = [
    ("missing_column", centerline(*(",".join(r.split(",")[:3]) for r in CIRCLE)), "expected 4"),
    ("text_value", centerline(*CIRCLE[:10], "1.0,2.0,wide,1.0", *CIRCLE[10:]), "non-numeric"),
    ("nan", centerline(*CIRCLE[:10], "1.0,nan,1.0,1.0", *CIRCLE[10:]), "non-finite"),
    ("inf_width", centerline(*CIRCLE[:10], "1.0,2.0,inf,1.0", *CIRCLE[10:]), "non-finite"),
    ("empty_field", centerline(*CIRCLE[:10], "1.0,,1.0,1.0", *CIRCLE[10:]), "non-numeric"),
    ("single_point", centerline(CIRCLE[0]), "at least 4 points, found 1"),
    ("two_points", centerline(*CIRCLE[:2]), "at least 4 points, found 2"),
    ("duplicate_points", centerline(*CIRCLE[:20], CIRCLE[19], *CIRCLE[20:]), "repeats the one before it"),
    ("all_identical", centerline(*[CIRCLE[0]] * 10), "all 10 centreline points are the same"),
    ("open_loop", centerline(*CIRCLE[:30]), "does not close"),
    ("negative_width", centerline(*CIRCLE[:5], CIRCLE[5].replace(",1.0,1.0", ",-0.5,1.0"), *CIRCLE[6:]), "widths must be > 0"),
    ("zero_width", centerline(*CIRCLE[:5], CIRCLE[5].replace(",1.0,1.0", ",1.0,0"), *CIRCLE[6:]), "widths must be > 0"),
    ("empty_file", "", "no centreline points"),
    ("only_header", HEADER + "\n", "no centreline points"),
    ("header_without_hash", "x_m,y_m,w_tr_right_m,w_tr_left_m\n" + "\n".join(CIRCLE), "header line must start with '#'"),
    ("semicolons", centerline(*(r.replace(",", ";") for r in CIRCLE)), "','-separated"),
    ("too_wide", centerline(*(f"{3 * np.cos(a):.4f},{3 * np.sin(a):.4f},4.0,4.0" for a in ANGLES)), "too wide for its curvature"),
    ("too_narrow_for_a_raceline", centerline(*(r.replace(",1.0,1.0", ",0.25,0.25") for r in CIRCLE)),
     "narrower than twice the raceline margin 0.3 m"),
    ("figure_eight", centerline(*(f"{10 * np.sin(a):.4f},{10 * np.sin(a) * np.cos(a):.4f},0.5,0.5" for a in ANGLES)),
     "intersects itself"),
    ("back_and_forth", centerline(*(f"{x},0,0.5,0.5" for x in (0, 1, 2, 3, 4, 5, 4, 3, 2, 1))), "cross"),
]

# (id, raceline file text, keyword), on the built-in c_track
RACELINES = [
    ("missing_columns", raceline([";".join(r.split(";")[:6]) for r in RL_ROWS]), "expected 7"),
    ("text_value", raceline([*RL_ROWS[:10], rl_row(10, vx="fast"), *RL_ROWS[11:]]), "non-numeric"),
    ("nan", raceline([*RL_ROWS[:10], rl_row(10, y="nan"), *RL_ROWS[11:]]), "non-finite"),
    ("outside_track", raceline(shifted(50.0)), "outside the track"),
    ("open_loop", raceline(RL_ROWS[: len(RL_ROWS) // 2]), "does not close"),
    ("repeated_point", raceline([*RL_ROWS[:10], rl_row(9, s=float(RL_ROWS[9].split(";")[0]) + 0.01), *RL_ROWS[10:]]),
     "repeats the one before it"),
    ("s_backwards", raceline([*RL_ROWS[:10], RL_ROWS[5], *RL_ROWS[11:]]), "s_m must increase"),
    ("negative_speed", raceline([*RL_ROWS[:10], rl_row(10, vx=-1.0), *RL_ROWS[11:]]), "vx_mps must be >= 0"),
    ("empty_file", "", "no raceline points"),
    ("comma_separated", raceline([r.replace(";", ",") for r in RL_ROWS]), "';'-separated"),
]

# (id, tire YAML text, keyword)
TIRE_FILES = [
    ("missing_mu", TIRES.replace("mu: 1.01\n", ""), "missing mu"),
    ("missing_rear", "\n".join(ln for ln in TIRES.splitlines() if not ln.startswith("rear")), "missing rear"),
    ("missing_front_B", TIRES.replace("B: 4.80, ", ""), "front needs exactly B, C, D, E (missing B)"),
    ("negative_mu", TIRES.replace("mu: 1.01", "mu: -1.01"), "mu=-1.01 must be > 0"),
    ("zero_peak", TIRES.replace("D: 0.650", "D: 0"), "front.D=0 must be > 0"),
    ("text_mu", TIRES.replace("mu: 1.01", "mu: grippy"), "mu='grippy' is not a number"),
    ("nan_mu", TIRES.replace("mu: 1.01", "mu: .nan"), "mu=nan is not finite"),
    ("unknown_key", TIRES + "grip: 3\n", "unknown tire key(s) grip"),
    ("unknown_pacejka_key", TIRES.replace("E: 0.373}", "E: 0.373, F: 1.0}"), "(unknown F)"),
    ("front_a_list", TIRES.replace("front: {B: 4.80, C: 2.16, D: 0.650, E: 0.373}", "front: [4.8, 2.16, 0.65, 0.373]"),
     "front must be a mapping"),
    ("a_list", "- 1.01\n- 4.8\n", "must be a mapping"),
    ("a_scalar", "grippy\n", "must be a mapping"),
    ("not_yaml", "mu: [1.01, 2\nfront: {\n", "not valid YAML"),
    ("empty", "", "empty tire parameter file"),
]

# (id, overrides, keyword): validate_train_config(default_config(overrides))
CONFIGS = [
    ("minutes_negative", ["minutes=-1"], "minutes=-1: must be > 0"),
    ("minutes_zero", ["minutes=0"], "minutes=0: must be > 0"),
    ("minutes_text", ["minutes=abc"], "minutes=abc: must be a finite number"),
    ("batteries_zero", ["batteries=0"], "batteries=0: must be >= 1"),
    ("deploy_at_negative", ["deploy_at_min=[5,-1]"], "deploy_at_min=[5, -1]: must be a list of minutes of driving > 0"),
    ("deploy_at_scalar", ["deploy_at_min=5"], "deploy_at_min=5: must be a list"),
    ("batteries_fraction", ["batteries=1.5"], "batteries=1.5: must be an integer"),
    ("seed_text", ["seed=abc"], "seed=abc: must be an integer"),
    ("utd_zero", ["algo.utd=0"], "algo.utd=0: must be > 0"),
    ("hdra_steps_zero", ["algo.hdra_steps=0"], "algo.hdra_steps=0: must be >= 1"),
    ("n_step_zero", ["algo.n_step=0"], "algo.n_step=0: must be >= 1"),
    ("lr_negative", ["sac.lr=-1"], "sac.lr=-1: must be > 0"),
    ("gamma_above_one", ["sac.gamma=1.5"], "sac.gamma=1.5: must be in (0, 1)"),
    ("tau_zero", ["sac.tau=0"], "sac.tau=0: must be in (0, 1]"),
    ("batch_size_zero", ["sac.batch_size=0"], "sac.batch_size=0: must be >= 1"),
    ("buffer_below_batch", ["sac.buffer_size=10"], "sac.buffer_size=10: must be >= sac.batch_size (256)"),
    ("warmup_zero", ["sac.warmup_frames=0"], "sac.warmup_frames=0: must be >= 1"),
    ("hidden_empty", ["sac.hidden=[]"], "sac.hidden=[]"),
    ("activation_unknown", ["sac.activation=nope"], "sac.activation=nope: must be one of relu"),
    ("update_unknown", ["sac.update=nope"], "sac.update=nope: must be one of fast_bf16, torchrl"),
    ("compile_text", ["sac.compile=maybe"], "sac.compile=maybe: must be true or false"),
    ("prior_missing", ["prior.data=/nonexistent/prior.pt"], "prior.data=/nonexistent/prior.pt: must be null or a prior-data file"),
    ("prior_not_a_prior", [f"prior.data={REPO}/pretrained/map_turbo.pt"], "not a prior-data file of pipeline.pretrain"),
    ("prior_fraction_above_one", ["prior.fraction=1.5"], "prior.fraction=1.5: must be in [0, 1]"),
    ("prior_updates_negative", ["prior.updates=-1"], "prior.updates=-1: must be >= 0"),
    ("safety_deploy_unknown", ["deploy_cfg.safety=nope"], "deploy_cfg.safety=nope: must be null (as in training) or one of none"),
    ("safety_model_ftg", ["safety=model", "controller=ftg"], "safety=model: the filter predicts the raceline controllers"),
    ("safety_deploy_model_ftg", ["deploy_cfg.safety=model", "controller=ftg"], "safety=model: the filter predicts"),
    ("safety_action_unknown", ["safety=model", "safety.action=nope"], "safety.action=nope: must be one of executed, proposed"),
    ("safety_scales_bad", ["safety=model", "safety.scales=[2.0]"], "safety.scales=[2.0]: must be a non-empty list"),
    ("safety_budget_zero", ["safety=model", "safety.budget_ms=0"], "safety.budget_ms=0"),
    ("safety_heading_bad", ["safety=model", "safety.heading=maybe"], "safety.heading=maybe: must be true or false"),
    ("safety_hold_bad", ["safety=model", "safety.hold=2"], "safety.hold=2: must be true or false"),
    ("safety_hold_e2e", ["safety=model", "safety.hold=true", "controller=none"], "safety.hold=true: it applies in residual mode"),
    ("safety_last_resort_bad", ["safety=model", "safety.last_resort=best"],
     "safety.last_resort=best: must be one of backup, longest"),
    ("safety_last_resort_e2e", ["safety=model", "safety.last_resort=longest", "controller=none"],
     "safety.last_resort=longest: it applies in residual mode"),
    ("safety_heading_margin_negative", ["safety=model", "safety.heading_margin=-0.1"], "safety.heading_margin=-0.1: must be >= 0"),
    ("safety_heading_margin_no_limit", ["safety=model", "safety.heading=false", "safety.heading_margin=0.05"],
     "safety.heading_margin=0.05: it applies with safety.heading=true"),
    ("safety_heading_margin_too_wide", ["safety=model", "safety.heading_margin=0.6"],
     "safety.heading_margin=0.6: must be below the heading filter's narrowest limit, rl.psi_filter[0]=0.5236"),
    ("safety_key_unknown", ["safety=model", "+safety.foo=1"], "safety: unknown key(s) foo"),
    ("rl_rate_zero", ["rl.rl_rate_hz=0"], "rl.rl_rate_hz=0: must be > 0"),
    ("speed_residual_length", ["rl.speed_residual=[1.0]"], "rl.speed_residual=[1.0]: must be a list of 2 numbers"),
    ("clean_laps_zero", ["deploy_cfg.clean_laps=0"], "deploy_cfg.clean_laps=0: must be >= 1"),
    ("max_laps_below_clean", ["deploy_cfg.max_laps=1", "deploy_cfg.clean_laps=5"],
     "deploy_cfg.max_laps=1: must be >= deploy_cfg.clean_laps (5)"),
    ("logger_unknown", ["logger=wandb"], "logger=wandb: must be one of csv, tensorboard"),
    ("transfer_track_unknown", ["transfer_track=nope"], "transfer_track=nope: must be a built-in track"),
    ("reference_unknown", ["references=[nope]"], "references=[nope]"),
    ("mpc_as_residual_base", ["controller=mpc"], "MPC is a reference controller"),
    ("custom_track_without_file", ["track=custom"], "track.centerline=???: a value is required"),
    ("centerline_does_not_exist", ["track=custom", "track.centerline=/does/not/exist.csv"],
     "centreline file not found: /does/not/exist.csv"),
    ("generated_length_negative", ["track=generated", "track.length=-5"], "length must be between 20 and 2000 m, got -5"),
    ("generated_width_too_wide", ["track=generated", "track.width=9"], "width must be a total track width between 1.0 and 6.0 m"),
    ("generated_corners_unknown", ["track=generated", "track.corners=sharp"], "corners must be one of standard, tight, got 'sharp'"),
    ("tires_file_does_not_exist", ["tires.file=/does/not/tires.yaml"], "tire parameter file not found: /does/not/tires.yaml"),
    ("tires_mu_negative", ["tires.mu=-1"], "tires config: mu=-1 must be > 0"),
    ("vehicle_mass_negative", ["env.vehicle.m=-1"], "env.vehicle.m=-1: must be > 0"),
    ("vehicle_front_length_negative", ["env.vehicle.l_f=-0.1"], "env.vehicle.l_f=-0.1: must be > 0"),
    ("vehicle_rear_length_zero", ["env.vehicle.l_r=0"], "env.vehicle.l_r=0: must be > 0"),
    ("vehicle_unknown_key", ["+env.vehicle.mass=3"], "unknown vehicle parameter(s): mass"),
    ("effects_unknown_key", ["+env.effects.wind=3"], "env.effects: unknown key(s) wind"),
]

# (id, overrides, keyword): Hydra's own composition errors, as the entry point prints them (one_line)
HYDRA = [
    ("controller_unknown", ["controller=nope"], "Could not find 'controller/nope'"),
    ("track_unknown", ["track=nope"], "Could not find 'track/nope'"),
    ("tires_unknown", ["tires=nope"], "Could not find 'tires/nope'"),
    ("typo_key", ["sac.lrr=1"], "sac.lrr"),
]


def snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def assert_one_named_line(message: str, keyword: str) -> None:
    assert "\n" not in message, f"more than one line: {message!r}"
    assert keyword in message, f"{keyword!r} not in {message!r}"
    assert "Traceback" not in message


def fails_in_a_folder(tmp_path: Path, name: str, text: str, load, keyword: str, errors=(TrackFileError,)) -> None:
    """Write ``text`` to ``tmp_path/name`` next to another file, load it, check the one-line error
    (naming the file and ``keyword``) and that nothing in the folder changed."""
    path = tmp_path / name
    path.write_text(text)
    (tmp_path / "other.txt").write_text("untouched\n")
    before = snapshot(tmp_path)
    with pytest.raises(errors) as e:
        load(path)
    assert_one_named_line(str(e.value), keyword)
    assert name in str(e.value)
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize("text, keyword", [pytest.param(t, k, id=i) for i, t, k in CENTERLINES])
def test_bad_centerline_file(tmp_path, text, keyword):
    fails_in_a_folder(tmp_path, "centerline.csv", text, lambda p: load_track("custom", centerline=p), keyword)


@pytest.mark.parametrize("text, keyword", [pytest.param(t, k, id=i) for i, t, k in RACELINES])
def test_bad_raceline_file(tmp_path, text, keyword):
    fails_in_a_folder(tmp_path, "raceline.csv", text, lambda p: load_track("c_track", raceline=p), keyword)


@pytest.mark.parametrize("text, keyword", [pytest.param(t, k, id=i) for i, t, k in TIRE_FILES])
def test_bad_tire_file(tmp_path, text, keyword):
    fails_in_a_folder(tmp_path, "tires.yaml", text, load_tires, keyword, errors=(ValueError,))


@pytest.mark.parametrize("overrides, keyword", [pytest.param(o, k, id=i) for i, o, k in CONFIGS])
def test_bad_config_value(overrides, keyword):
    with pytest.raises((ConfigError, ValueError)) as e:
        validate_train_config(default_config(overrides))
    assert_one_named_line(str(e.value), keyword)


def test_compile_without_a_cxx_compiler_is_refused_in_one_line(monkeypatch):
    """sac.compile=true where inductor would find no C++ compiler: the run is refused before it starts,
    with what to do (not inductor's traceback from the trainer process)."""
    monkeypatch.setenv("CXX", "/nonexistent/g++")
    with pytest.raises(ConfigError) as e:
        validate_train_config(default_config([]))
    assert_one_named_line(str(e.value), "sac.compile=true: needs a C++ compiler")
    assert "sac.compile=false" in str(e.value)
    validate_train_config(default_config(["sac.compile=false"]))  # eager needs none
    validate_train_config(default_config(["sac.update=torchrl"]))


@pytest.mark.parametrize("overrides, keyword", [pytest.param(o, k, id=i) for i, o, k in HYDRA])
def test_bad_override_is_hydras_error_on_one_line(overrides, keyword):
    with pytest.raises(Exception) as e:
        default_config(overrides)
    assert_one_named_line(one_line(e.value), keyword)


@pytest.mark.parametrize("name", ["centerline.bin", "folder"])
def test_binary_or_folder_as_a_centerline(tmp_path, name):
    path = tmp_path / name
    if name == "folder":
        path.mkdir()
    else:
        path.write_bytes(b"\x00\xff\xfe\x81 binary")
    before = snapshot(tmp_path)
    with pytest.raises(TrackFileError) as e:
        read_centerline(path)
    assert_one_named_line(str(e.value), name)
    assert snapshot(tmp_path) == before


def test_bad_track_files_fail_validation_with_their_own_error(tmp_path):
    """Through the config (track=custom track.centerline=... track.raceline=..., tires.file=...): the file's error."""
    (tmp_path / "open.csv").write_text(CENTERLINES[9][1])
    (tmp_path / "ok.csv").write_text(centerline(*CIRCLE))
    (tmp_path / "far.csv").write_text(raceline(shifted(50.0)))
    (tmp_path / "tires.yaml").write_text(TIRES.replace("mu: 1.01", "mu: -2"))
    before = snapshot(tmp_path)
    for overrides, keyword in [
        (["track=custom", f"track.centerline={tmp_path / 'open.csv'}"], "open.csv: the track does not close"),
        (["track=custom", f"track.centerline={tmp_path / 'ok.csv'}", f"track.raceline={tmp_path / 'far.csv'}"],
         "far.csv: 400 of 400 raceline points lie outside the track"),
        ([f"tires.file={tmp_path / 'tires.yaml'}"], "tires.yaml: mu=-2 must be > 0"),
    ]:
        with pytest.raises((TrackFileError, ValueError)) as e:
            validate_train_config(default_config(overrides))
        assert_one_named_line(str(e.value), keyword)
    assert snapshot(tmp_path) == before


def test_the_default_configs_pass():
    for overrides in ([], ["controller=pp"], ["controller=none"], ["controller=ftg", "track=y_track", "tires=tpu"]):
        validate_train_config(default_config(overrides))


# ---- end to end: python -m pipeline.train, nothing spawned, nothing of an existing run changed ----

def fake_run(folder: Path) -> Path:
    """A run directory as a finished residual MAP run leaves it (config and summary only, no training).
    Its baseline is recorded as done and it names an unknown reference controller: should a resume get
    past its checks today, it stops at that reference (before the first battery), starting nothing."""
    folder.mkdir()
    cfg = default_config(["minutes=0.05"])
    cfg["references"] = ["not_a_controller"]
    OmegaConf.save(OmegaConf.create(cfg), folder / "config.yaml")
    (folder / "summary.json").write_text(json.dumps({
        "controller": "map", "track": "c_track", "tires": "turbo", "seed": 0, "mode": "residual", "status": "done",
        "batteries": [{"number": 1, "track": "c_track", "driven_before_s": 0.0, "driven_after_s": 1200.0}],
        "deployments": [], "baselines": [{"controller": "map", "track": "c_track", "dir": "baseline"}]}))
    return folder


def not_a_run(folder: Path) -> Path:
    folder.mkdir()
    (folder / "notes.txt").write_text("not a run\n")
    return folder


E2E = [
    pytest.param(["minutes=-1"], None, "minutes=-1: must be > 0", id="minutes_negative"),
    pytest.param(["track=custom", "track.centerline=/does/not/exist.csv"], None, "not found: /does/not/exist.csv",
                 id="centerline_missing"),
    pytest.param(["env.vehicle.m=-1"], None, "env.vehicle.m=-1", id="vehicle_mass_negative"),
    pytest.param(["controller=nope"], None, "Could not find 'controller/nope'", id="hydra_unknown_controller"),
    pytest.param(["sac.lrr=1"], None, "sac.lrr", id="hydra_typo_key"),
    pytest.param([], not_a_run, "is not a training run directory", id="resume_not_a_run"),
    pytest.param(["controller=none", "minutes=0.05"], fake_run, "resume", id="resume_other_mode"),
    pytest.param(["minutes=-1"], fake_run, "minutes=-1", id="resume_minutes_negative"),
]


@pytest.mark.slow
@pytest.mark.parametrize("overrides, existing, keyword", E2E)
def test_train_entry_point_refuses_bad_input(tmp_path, overrides, existing, keyword):
    run_dir = tmp_path / "run"
    args = list(overrides)
    before = None
    if existing is not None:
        resumed = existing(tmp_path / "existing")
        before = snapshot(resumed)
        args.append(f"resume={resumed}")
    out = subprocess.run([sys.executable, "-m", "pipeline.train", *args, f"hydra.run.dir={run_dir}"], cwd=REPO,
                         capture_output=True, text=True, timeout=60)
    text = out.stdout + out.stderr
    assert out.returncode != 0
    assert "Traceback" not in text, text[-3000:]
    assert keyword in text, text[-3000:]
    ours = [ln for ln in out.stderr.splitlines() if ln.startswith("pipeline.train: ")]
    if ours:  # the entry point's own report: exactly one line, exit status 2
        assert len(ours) == 1 and keyword in ours[0] and out.returncode == 2, text[-3000:]
    else:  # Hydra's: its first line names the problem
        assert keyword in out.stderr.strip().splitlines()[0], text[-3000:]
    for folder in (run_dir, tmp_path / "existing"):
        for spawned in ("control.bin", "learner", "events.csv"):
            assert not (folder / spawned).exists(), f"{folder / spawned} exists: something was started"
    assert not run_dir.exists(), "a run that never started leaves no run directory"
    if before is not None:
        assert snapshot(tmp_path / "existing") == before, "the existing run was changed"


@pytest.mark.parametrize("command", ["pipeline.drive", "pipeline.evaluate"])
def test_drive_and_evaluate_refuse_bad_input_in_one_line(tmp_path, command):
    run_dir = tmp_path / "run"
    out = subprocess.run([sys.executable, "-m", command, "track=generated", "track.length=-5", f"hydra.run.dir={run_dir}"],
                         cwd=REPO, capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "Traceback" not in out.stderr, out.stderr[-3000:]
    assert out.stderr.strip().splitlines() == [f"{command}: track=generated (seed=0, length=-5, width=None, noise=0.02, "
                                               "width_scale=1.0, corners=standard): length must be between 20 and 2000 m, got -5"]
    assert not run_dir.exists(), "nothing ran: no run directory is left behind"


def test_evaluate_refuses_a_policy_that_is_not_a_training_run_in_one_line(tmp_path):
    run_dir = tmp_path / "run"
    out = subprocess.run([sys.executable, "-m", "pipeline.evaluate", f"policy={tmp_path}", f"hydra.run.dir={run_dir}"],
                         cwd=REPO, capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "Traceback" not in out.stderr, out.stderr[-3000:]
    assert out.stderr.strip().splitlines() == [f"pipeline.evaluate: policy={tmp_path}: not a training run directory with "
                                               "a checkpoint (<run>/config.yaml and <run>/learner/checkpoint.pt), nor an "
                                               "exported pretrained checkpoint"]
    assert not run_dir.exists()
    notes = tmp_path / "policy.pt"
    notes.write_text("not a checkpoint")
    out = subprocess.run([sys.executable, "-m", "pipeline.evaluate", f"policy={notes}", f"hydra.run.dir={run_dir}"],
                         cwd=REPO, capture_output=True, text=True, timeout=60)
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 2 and len(lines) == 1 and lines[0].startswith(f"pipeline.evaluate: no readable checkpoint in {tmp_path}")


@pytest.mark.parametrize("override,named", [("deploy_safety=model", "deploy_safety=model"),
                                            ("safety.heading_margin=0.05", "safety.heading_margin")])
def test_evaluate_refuses_deploy_safety_without_a_policy_in_one_line(tmp_path, override, named):
    out = subprocess.run([sys.executable, "-m", "pipeline.evaluate", override,
                          f"hydra.run.dir={tmp_path / 'run'}"], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and out.stderr.strip().splitlines() == [
        f"pipeline.evaluate: {named}: a classical controller drives unguarded; it applies with policy="]
