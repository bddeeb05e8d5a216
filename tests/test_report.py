"""pipeline.report on hand-made run directories with known laps: per-seed and combined rows, pooled
baselines, violations, the ablation's last-minutes metrics across batteries, failed and incomplete runs."""
from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from envs.laps import Lap
from pipeline.reporting.sweep_report import report
from pipeline.runs.protocol import deployment_metrics
from rl_env.env import EventLog

CLEAN = 3  # deploy_cfg.clean_laps of the hand-made runs


def config(controller="map", track="c_track", tires="turbo", seed=0, algo=(True, 3, True)) -> dict:
    return {"controller": {"name": controller}, "track": {"name": track}, "tires": {"name": tires}, "seed": seed,
            "rl": {"mode": "e2e" if controller == "none" else "residual"}, "deploy_cfg": {"clean_laps": CLEAN},
            "algo": dict(zip(("async", "n_step", "hdra"), algo))}


def write_laps(out: Path, laps: list[tuple[float, int]], extra: dict | None = None) -> dict:
    """A deployment directory: laps.csv (a standing-start lap first, then the given (time, violations))
    and summary.json with the protocol's metrics of those laps."""
    out.mkdir(parents=True)
    t, objs = 0.0, []
    for i, (lap_time, violations) in enumerate([(12.0, 0), *laps]):
        objs.append(Lap(i, t, t + lap_time, 1000.0 + t + lap_time, violations, 7.0, i == 0))
        t += lap_time
    with open(out / "laps.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["lap", "sim_time", "wall_time", "lap_time", "violation", "max_speed", "standing_start"])
        for lap in objs:
            w.writerow([lap.index, lap.t_end, lap.wall_end, lap.time, int(not lap.clean), lap.max_speed, int(lap.standing_start)])
    m = deployment_metrics(objs, CLEAN)
    summary = {**m, "verdict": "ok" if m["complete"] else "capped", **(extra or {})}
    (out / "summary.json").write_text(json.dumps(summary))
    return summary


def make_run(root: Path, name: str, cfg: dict, deployments=(), baselines=(), batteries=(), events=(),
             status="done") -> Path:
    """A run directory as pipeline.train writes it. deployments: (label, track, dir, laps, T_min);
    baselines: (controller, track, dir, laps); events: (wall_time, sim_time, event, lap_time, clean)."""
    run = root / name
    run.mkdir(parents=True)
    (run / "config.yaml").write_text(yaml.safe_dump(cfg))
    summary = {"controller": cfg["controller"]["name"], "track": cfg["track"]["name"], "tires": cfg["tires"]["name"],
               "seed": cfg["seed"], "status": status, "started": 0.0, "finished": 600.0,
               "train": {"minutes_driven": max([b["driven_after_s"] for b in batteries], default=0.0) / 60.0,
                         "wall_s": 600.0},
               "batteries": list(batteries), "deployments": [], "baselines": []}
    for label, track, sub, laps, t in deployments:
        summary["deployments"].append({**write_laps(run / sub, laps), "label": label, "track": track, "dir": sub,
                                       "T_min": t})
    for ctrl, track, sub, laps in baselines:
        summary["baselines"].append({**write_laps(run / sub, laps), "controller": ctrl, "track": track, "dir": sub})
    (run / "summary.json").write_text(json.dumps(summary))
    with open(run / "events.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["wall_time", "sim_time", "env_step", "event", "lap_time", "clean", "max_speed", "psi_filter", "alpha"])
        for wall, sim, event, lap_time, clean in events:
            w.writerow([wall, sim, 0, event, lap_time, clean, "", 0.5, 1.0])
    return run


def row(md: str, name: str) -> list[str]:
    """The cells of the table row named ``name`` (the first one)."""
    line = next(line for line in md.splitlines() if line.startswith(f"| {name} |"))
    return [c.strip() for c in line.strip("|").split("|")]


@pytest.fixture
def seeds_sweep(tmp_path) -> Path:
    """RL-MAP, two seeds on the C-track (seed 0 with a violation before its third clean lap), MAP
    deployed by both, one run that failed and one that was killed."""
    root = tmp_path / "sweep"
    make_run(root, "s0", config(seed=0), [("1 battery", "c_track", "deploy", [(10.0, 0), (10.4, 1), (10.2, 0), (10.1, 0)], 20.0)],
             [("map", "c_track", "baseline", [(11.0, 0), (11.1, 0), (11.2, 0)])])
    make_run(root, "s1", config(seed=1), [("1 battery", "c_track", "deploy", [(9.8, 0), (9.9, 0), (10.3, 0)], 21.0)],
             [("map", "c_track", "baseline", [(11.3, 0), (10.9, 0), (11.0, 0)])])
    failed = root / "s2"
    failed.mkdir()
    (failed / "config.yaml").write_text(yaml.safe_dump(config(seed=2)))
    (failed / "failure.json").write_text(json.dumps({"error": "RuntimeError", "message": "acting process died\nmore"}))
    make_run(root, "s3", config(seed=3), status="running")
    return root


def test_seed_rows_combined_row_and_pooled_baseline(seeds_sweep, tmp_path):
    md = report(seeds_sweep, tmp_path / "out")
    # per seed: the protocol's metrics (seed 0: its lap with a violation is not a clean lap but counts in n_bound)
    assert row(md, "RL-MAP, seed 0")[1:8] == ["10.00", "10.20", "10.10", "0.100", "1", "0", "4"]
    assert row(md, "RL-MAP, seed 1")[1:8] == ["9.80", "10.30", "10.00", "0.265", "0", "0", "3"]
    # combined: statistics over the six clean laps pooled, violations and laps summed, T averaged
    pooled = [10.0, 10.2, 10.1, 9.8, 9.9, 10.3]
    assert row(md, "RL-MAP, combined")[1:10] == ["9.80", "10.30", f"{np.mean(pooled):.2f}",
                                                f"{np.std(pooled, ddof=1):.3f}", "1", "0", "7", "20.5", "ok"]
    baseline = [11.0, 11.1, 11.2, 11.3, 10.9, 11.0]
    assert row(md, "MAP baseline")[1:4] == ["10.90", "11.30", f"{np.mean(baseline):.2f}"]
    assert (tmp_path / "out" / "report.md").read_text() == md
    assert (tmp_path / "out" / "histograms_c_track_turbo.png").read_bytes()[:4] == b"\x89PNG"


def test_failed_and_incomplete_runs_are_listed_not_aggregated(seeds_sweep, tmp_path):
    md = report(seeds_sweep, tmp_path / "out")
    assert "4 runs: 2 done, 1 failed, 1 incomplete" in md
    failed = row(md, "s2")
    assert failed[1] == "failed" and failed[5] == "2" and failed[-1] == "RuntimeError: acting process died"
    assert row(md, "s3")[1] == "incomplete"
    assert "seed 2" not in md and "seed 3" not in md


def test_transfer_and_battery_stages_get_their_own_rows_per_track(tmp_path):
    root = tmp_path / "sweep"
    for seed in (0, 1):
        make_run(root, f"t{seed}", config(seed=seed), [
            ("1 battery", "c_track", "deploy_1_battery", [(9.0, 0)] * 3, 20.0),
            ("zero-shot", "y_track", "deploy_zero_shot", [(8.5, 2), (8.0, 0), (8.2, 0), (8.4, 0)], 0.0),
            ("few-shot", "y_track", "deploy", [(7.8, 0), (7.9, 0), (7.7, 0)], 20.0)],
            [("map", "c_track", "baseline", [(10.0, 0)] * 3), ("map", "y_track", "baseline_map_y_track", [(8.6, 0)] * 3)])
    md = report(root, tmp_path / "out")
    c, y = md.index("### c_track, turbo tires"), md.index("### y_track, turbo tires")
    assert row(md[c:], "RL-MAP (1 battery), combined")[1] == "9.00"
    assert row(md[y:], "RL-MAP (zero-shot), combined")[1:6] == ["8.00", "8.40", "8.20", "0.179", "4"]
    assert row(md[y:], "RL-MAP (few-shot), combined")[1:4] == ["7.70", "7.90", "7.80"]
    assert row(md[y:], "MAP baseline")[1] == "8.60"
    assert (tmp_path / "out" / "histograms_y_track_turbo.png").is_file()


def test_ablation_window_covers_the_last_minutes_of_driving_across_batteries(tmp_path):
    """Two batteries of 120 s: the second battery's car clock starts again at 0, so its events at
    sim 40-110 s are at 160-230 s of driving; the last 3 minutes are 60-240 s."""
    root = tmp_path / "sweep"
    batteries = [{"number": 1, "track": "c_track", "driven_before_s": 0.0, "driven_after_s": 120.0, "wall_start": 100.0},
                 {"number": 2, "track": "c_track", "driven_before_s": 120.0, "driven_after_s": 240.0, "wall_start": 200.0}]
    events = [(110.0, 30.0, "lap", 12.0, 1),      # 30 s of driving: before the window
              (115.0, 50.0, "violation", "", ""),  # 50 s: before the window
              (120.0, 70.0, "lap", 11.0, 1),      # 70 s: in
              (210.0, 40.0, "violation", "", ""),  # 160 s: in
              (220.0, 60.0, "lap", 10.5, 0),      # 180 s: in, a lap with a violation
              (230.0, 110.0, "lap", 10.0, 1)]     # 230 s: in
    make_run(root, "hdra", config("none", seed=0), batteries=batteries, events=events)
    make_run(root, "td1", config("none", seed=0, algo=(True, 1, False)), batteries=batteries[:1],
             events=[(110.0, 70.0, "lap", 13.0, 1), (111.0, 75.0, "violation", "", "")])
    md = report(root, tmp_path / "out")
    assert row(md, "E2E, HDRA+TD3, Async")[1:9] == ["10.00", "11.00", "10.50", "0.707", "3.0", "1.0", "0.0", "1"]
    # a 2-minute run: its whole driving is within the window
    assert row(md, "E2E, TD1, Async")[1:9] == ["13.00", "13.00", "13.00", "—", "1.0", "1.0", "0.0", "1"]
    assert (tmp_path / "out" / "training_c_track_turbo.png").is_file()
    # the runs table: each run's training laps and violations over all its batteries (events.csv)
    assert row(md, "hdra")[7:9] == ["4", "2"] and row(md, "td1")[7:9] == ["1", "1"]
    assert row(md, "hdra")[9] == "—"  # an events.csv from before recoveries' violations were logged


def test_runs_table_counts_the_recoveries_violations_apart(tmp_path):
    """A recovery that leaves the track is a crash too, but not the agent's training violation."""
    root = tmp_path / "sweep"
    batteries = [{"number": 1, "track": "c_track", "driven_before_s": 0.0, "driven_after_s": 120.0, "wall_start": 100.0}]
    run = make_run(root, "e2e", config("none", seed=0), batteries=batteries)
    rows = [("lap", 1), ("violation", ""), ("recovery_violation", ""), ("recovery_violation", ""), ("lap", 2)]
    with open(run / "events.csv", "w", newline="") as f:
        w = csv.DictWriter(f, EventLog.FIELDS)
        w.writeheader()
        for k, (event, violations) in enumerate(rows):
            w.writerow({"wall_time": 101.0 + k, "sim_time": 10.0 * k, "event": event, "violations": violations})
    assert row(report(root, tmp_path / "out"), "e2e")[7:10] == ["2", "1", "2"]


def test_ablation_row_gives_the_seed_range_and_the_time_to_the_first_clean_lap(tmp_path):
    """Three seeds of one arm over 240 s: seed 0 clean from 60 s, seed 1 from 150 s, seed 2 never;
    the seeds' own window means are 10.5 and 11.5 s."""
    root = tmp_path / "sweep"
    batteries = [{"number": 1, "track": "c_track", "driven_before_s": 0.0, "driven_after_s": 240.0, "wall_start": 100.0}]
    make_run(root, "s0", config("none", seed=0), batteries=batteries,
             events=[(101.0, 30.0, "lap", 14.0, 0), (102.0, 60.0, "lap", 13.0, 1),
                     (103.0, 100.0, "lap", 10.0, 1), (104.0, 200.0, "lap", 11.0, 1)])
    make_run(root, "s1", config("none", seed=1), batteries=batteries,
             events=[(101.0, 150.0, "lap", 12.0, 1), (102.0, 230.0, "lap", 11.0, 1)])
    make_run(root, "s2", config("none", seed=2), batteries=batteries,
             events=[(101.0, 120.0, "lap", 12.5, 0), (102.0, 125.0, "violation", "", "")])
    md = report(root, tmp_path / "out")
    cells = row(md, "E2E")  # one arm: no algorithm in its name
    # seed 2 had no clean lap; range 11.5 - 10.5; first clean (1.0 + 2.5) / 2 min
    assert cells[8:11] == ["3 (2 with clean laps)", "1.00", "1.8 (2)"]


def test_transfer_training_window_and_first_clean_lap_are_on_the_transfer_track(tmp_path):
    """A battery on the C-track (clean from 60 s), then one on the Y-track (clean from 150 s of
    driving): the last-minutes table is the Y-track's, its first clean lap at 2.5 min."""
    root = tmp_path / "sweep"
    batteries = [{"number": 1, "track": "c_track", "driven_before_s": 0.0, "driven_after_s": 120.0, "wall_start": 100.0},
                 {"number": 2, "track": "y_track", "driven_before_s": 120.0, "driven_after_s": 240.0, "wall_start": 200.0}]
    make_run(root, "t0", config(seed=0), batteries=batteries,
             events=[(110.0, 60.0, "lap", 10.0, 1), (205.0, 20.0, "lap", 8.0, 0), (210.0, 30.0, "lap", 7.5, 1)])
    md = report(root, tmp_path / "out")
    assert "### c_track, turbo tires: training before the transfer" in md
    assert "### c_track, turbo tires: last" not in md
    y = md.index("### y_track, turbo tires: last")
    assert row(md[y:], "RL-MAP")[1] == "7.50" and row(md[y:], "RL-MAP")[10] == "2.5 (1)"


@pytest.mark.slow
def test_a_directory_without_runs_is_a_clear_error(tmp_path):
    (tmp_path / "empty").mkdir()
    for target, message in ((tmp_path / "empty", "no run directories"), (tmp_path / "missing", "is not a directory")):
        out = subprocess.run([sys.executable, "-m", "pipeline.report", str(target)], capture_output=True, text=True)
        assert out.returncode != 0 and message in out.stderr, out.stderr


@pytest.mark.slow
def test_several_sweeps_make_one_markdown_file_whose_figures_resolve(seeds_sweep, tmp_path):
    other = tmp_path / "other"
    make_run(other, "pp", config("pp"), [("1 battery", "c_track", "deploy", [(9.5, 0)] * 3, 20.0)],
             [("pp", "c_track", "baseline", [(10.6, 0)] * 3)])
    markdown = tmp_path / "docs" / "RESULTS.md"
    reading = tmp_path / "notes" / "reading.md"
    reading.parent.mkdir()
    reading.write_text("# Reading\n\nRL-MAP is 9.9 % faster than MAP (a hand-written number).\n")
    out = subprocess.run([sys.executable, "-m", "pipeline.report", str(seeds_sweep), str(other), "--out",
                          str(tmp_path / "figures"), "--markdown", str(markdown), "--title", "Results",
                          "--reading", str(reading)], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    md = markdown.read_text()
    assert md.startswith("# Results") and md.count("\n## Report: ") == 2
    # The hand-written reading is linked, not copied: the generated file holds only what the generator computed.
    assert "9.9 %" not in md and md.rstrip().endswith("[../notes/reading.md](../notes/reading.md).")
    assert "| RL-MAP, combined |" in md and "| RL-PP |" in md and "| PP baseline |" in md
    links = [line.split("](")[1].rstrip(")") for line in md.splitlines() if line.startswith("![")]
    assert links and all((markdown.parent / link).is_file() for link in links)


@pytest.mark.slow
def test_a_report_generated_before_goes_into_a_combined_report_as_it_is(seeds_sweep, tmp_path):
    """Run directories stay local; their committed reports (report.md and figures) can still be
    combined with a new sweep's: the old section is included verbatim, its figures linked."""
    old = tmp_path / "docs" / "results" / "old_seeds"
    report = subprocess.run([sys.executable, "-m", "pipeline.report", str(seeds_sweep), "--out", str(old)],
                            capture_output=True, text=True)
    assert report.returncode == 0, report.stderr
    other = tmp_path / "other"
    make_run(other, "pp", config("pp"), [("1 battery", "c_track", "deploy", [(9.5, 0)] * 3, 20.0)],
             [("pp", "c_track", "baseline", [(10.6, 0)] * 3)])
    markdown = tmp_path / "RESULTS.md"
    out = subprocess.run([sys.executable, "-m", "pipeline.report", str(old), str(other), "--out",
                          str(tmp_path / "docs" / "results"), "--markdown", str(markdown)], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    md = markdown.read_text()
    old_md = (old / "report.md").read_text()
    assert f"Generated by `python -m pipeline.report {seeds_sweep}`" in md and "| RL-PP |" in md
    assert row(md, "RL-MAP, combined") == row(old_md, "RL-MAP, combined")
    links = [line.split("](")[1].rstrip(")") for line in md.splitlines() if line.startswith("![")]
    assert any(link.startswith("docs/results/old_seeds/") for link in links)
    assert links and all((markdown.parent / link).is_file() for link in links)


def test_a_safety_sweep_compares_violations_per_battery_against_the_heading_filter(tmp_path):
    """safety=heading and safety=model arms, two seeds each, a filter arm with other options (compared against the
    same heading arm), plus a variant that only its name tells apart (the mismatch arm on the same track):
    violations and interventions per battery, the change against heading, the deployment, and the
    cumulative-violations figure."""
    root = tmp_path / "sweep"
    battery = {"number": 1, "track": "c_track", "driven_before_s": 0.0, "driven_after_s": 1200.0, "wall_start": 0.0}
    runs = [("rl_map", "heading", 0, 10, 0, []), ("rl_map", "heading", 1, 6, 0, []), ("rl_map", "model", 0, 1, 40, []),
            ("rl_map", "model", 1, 3, 60, []), ("rl_map", "model", 0, 4, 200, ["safety.action=executed"]),
            ("mismatch", "model", 0, 5, 90, [])]
    for variant, safety, seed, violations, interventions, options in runs:
        events = [(1.0 + k, 10.0 * k, "violation", "", "") for k in range(violations)]
        events += [(100.0, 300.0, "lap", 9.5, 1)] + [(101.0 + k, 301.0, "safety", "", "") for k in range(interventions)]
        run = make_run(root, f"{variant}_{safety}{len(options)}_s{seed}", config(seed=seed),
                       [("1 battery", "c_track", "deploy", [(9.0, 0), (9.1, 0), (9.2, 0)], 20.0)],
                       batteries=[{**battery, "violations": violations, "interventions": interventions}], events=events)
        (run / ".hydra").mkdir()
        (run / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump([f"+variant={variant}", f"seed={seed}",
                                                                        f"safety={safety}", *options]))
        summary = json.loads((run / "summary.json").read_text())
        summary["safety"] = {"train": safety, "deploy": safety}
        (run / "summary.json").write_text(json.dumps(summary))
    md = report(root, tmp_path / "out")
    section = md[md.index("## Safety"):md.index("## Training")]
    heading, model = row(section, "RL-MAP, safety=heading, rl_map"), row(section, "RL-MAP, safety=model, rl_map")
    assert heading[1:5] == ["2", "8.0 [6–10]", "0.0 [0–0]", "—"]
    assert model[1:5] == ["2", "2.0 [1–3]", "50.0 [40–60]", "-75 %"]  # 2 against 8 per battery
    assert model[5] == "5.0"  # the first clean lap at 300 s of driving
    assert model[6] == "1 battery: 9.10 (0, ok)"
    assert row(section, "RL-MAP, safety=model, mismatch")[1:5] == ["1", "5.0 [5–5]", "90.0 [90–90]", "—"]
    executed = row(section, "RL-MAP, safety.action=executed, safety=model, rl_map")
    assert executed[1:5] == ["1", "4.0 [4–4]", "200.0 [200–200]", "-50 %"]
    assert (tmp_path / "out" / "violations_c_track_turbo.png").stat().st_size > 10_000


def test_a_utd_sweep_reports_deployment_lap_time_over_driving_time(tmp_path):
    """Runs that deployed their policy at 5 and 10 minutes of driving (``deploy_at_min``) and after the battery,
    at two UTDs: per arm (ordered by value, 3.2 before 12.8) the first clean training lap under MAP's t_μ, t_μ at
    each minute over the seeds (a capped one counted), violations, updates, training wall time; and the figure."""
    root = tmp_path / "sweep"
    battery = {"number": 1, "track": "c_track", "driven_before_s": 0.0, "driven_after_s": 1200.0, "wall_start": 0.0}
    base = [(11.0, 0), (11.0, 0), (11.0, 0)]
    for utd, seed, t5, first_under in ((3.2, 0, 10.6, 400.0), (3.2, 1, 10.4, 500.0), (12.8, 0, 9.8, 120.0)):
        events = [(1.0, 60.0, "lap", 11.5, 1), (2.0, first_under, "lap", 10.9, 1), (3.0, 700.0, "violation", "", "")]
        run = make_run(root, f"utd{utd}_s{seed}", config(seed=seed),
                       [("1 battery", "c_track", "deploy", [(9.0, 0), (9.2, 0), (9.1, 0)], 20.0)],
                       [("map", "c_track", "baseline", base)],
                       batteries=[{**battery, "wall_end": 60.0 * 10 * utd / 3.2}], events=events)
        (run / ".hydra").mkdir()
        (run / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump([f"seed={seed}", f"algo.utd={utd}"]))
        summary = json.loads((run / "summary.json").read_text())
        summary["train"]["updates"] = int(38400 * utd / 3.2)
        summary["snapshots"] = [
            {**write_laps(run / "deploy_5min", [(t5, 0), (t5, 0), (t5, 0)]), "minutes": 5, "track": "c_track",
             "dir": "deploy_5min", "driven_s": 304.0},
            {**write_laps(run / "deploy_10min", [(9.5, 1), (9.5, 0)] if utd == 3.2 and seed == 1 else [(9.5, 0)] * 3),
             "minutes": 10, "track": "c_track", "dir": "deploy_10min", "driven_s": 603.0}]
        (run / "summary.json").write_text(json.dumps(summary))
    md = report(root, tmp_path / "out")
    section = md[md.index("## Learning over driving time"):md.index("## Training")]
    assert "| arm | seeds | first clean lap < MAP t_μ [min] | t_μ after 5 min [s] | t_μ after 10 min [s] | t_μ after 20 min" in section
    slow, fast = row(section, "RL-MAP, algo.utd=3.2"), row(section, "RL-MAP, algo.utd=12.8")
    assert section.index("algo.utd=3.2 |") < section.index("algo.utd=12.8 |")
    assert slow[1:6] == ["2", "7.5 [6.7–8.3] (2)", "10.50 [10.40–10.60]", "9.50 [9.50–9.50], 1/2 capped", "9.10 [9.10–9.10]"]
    assert fast[1:3] == ["1", "2.0 [2.0–2.0] (1)"] and fast[3] == "9.80 [9.80–9.80]"
    assert slow[6:9] == ["1.0 [1–1]", "38400", "10.0"] and fast[7:9] == ["153600", "40.0"]
    assert (tmp_path / "out" / "learning_c_track_turbo.png").stat().st_size > 10_000


def make_evaluation(root: Path, name: str, laps: list[tuple[float, int]], track="c_track", tires="turbo",
                    policy: str | None = None, safety: str | None = None, settings: dict | None = None) -> Path:
    """A pipeline.evaluate run directory: Hydra's record of the job, laps.csv and summary.json."""
    run = root / name
    extra = {"controller": "RL-MAP" if policy else "map", "track": track, "tires": tires, "seed": 0,
             **({"policy": policy, "safety": safety} if policy else {}),
             **({"safety_settings": settings} if settings else {})}
    write_laps(run, laps, extra)
    (run / ".hydra").mkdir()
    (run / ".hydra" / "config.yaml").write_text(yaml.safe_dump({"clean_laps": CLEAN, "max_laps": 5, "policy": policy}))
    return run


def test_an_evaluate_sweep_compares_each_policy_with_its_base_on_each_track(tmp_path):
    """Zero-shot deployments (pipeline.evaluate runs): per track and tires the base's t_μ and each policy's with its
    change against it; per policy the clean deployments and those at or below the base, a capped one counted as not."""
    root = tmp_path / "sweep"
    ckpt = "/x/pretrained/map_turbo.pt"
    make_evaluation(root, "c_map", [(10.0, 0)] * 3)
    make_evaluation(root, "c_rl", [(9.0, 0), (9.5, 1), (9.0, 0), (9.0, 0)], policy=ckpt, safety="model",
                    settings={"heading_margin": 0.05})
    make_evaluation(root, "y_map", [(8.0, 0)] * 3, track="y_track")
    make_evaluation(root, "y_rl", [(7.0, 1)] * 5, track="y_track", policy=ckpt, safety="model",
                    settings={"heading_margin": 0.05})  # 5 laps, all with violations: capped
    for name in ("gen_s11_250m", "gen_s3_120m"):  # listed by the circuit's number, not alphabetically
        make_evaluation(root, f"{name}_map", [(20.0, 0)] * 3, track=name)
    (root / "died" / ".hydra").mkdir(parents=True)
    (root / "died" / ".hydra" / "config.yaml").write_text(yaml.safe_dump({"clean_laps": CLEAN}))
    (root / "multirun.yaml").write_text(yaml.safe_dump({"hydra": {"job": {"name": "evaluate"}, "overrides": {
        "task": ["+experiment=generalist_zero_shot"]}}}))
    md = report(root, tmp_path / "report")
    assert "Sweep: `python -m pipeline.evaluate -m +experiment=generalist_zero_shot`" in md
    arm = "RL-MAP map_turbo.pt, safety=model heading_margin=0.05"
    assert row(md, "track")[2:] == ["MAP t_μ [s]", arm, "vs base"]
    assert row(md, "c_track") == ["c_track", "turbo", "10.00 (n_bound 0)", "9.00 (n_bound 1)", "-10.0 %"]
    assert row(md, "y_track") == ["y_track", "turbo", "8.00 (n_bound 0)", "capped: 0 clean laps in 5, n_bound 5", "—"]
    assert (f"**{arm}**: clean (complete, n_bound 0) on 0 of 2; t_μ at or below the base on 1 of 2 (1 without a "
            "comparison: the policy or the base capped, or no base run); mean change against the base over the 1 "
            "compared: -10.0 %.") in md
    assert md.index("| c_track |") < md.index("| gen_s3_120m |") < md.index("| gen_s11_250m |") < md.index("| y_track |")
    assert "1 of 7 runs have no summary (running, or died): died." in md
    assert (tmp_path / "report" / "vs_base.png").stat().st_size > 0
    assert "## Runs" not in md  # no training runs: no training sections
