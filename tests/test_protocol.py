"""The deployment protocol's metrics and stop rule on hand-made laps (pipeline/metrics.py)."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from envs.laps import Lap
from pipeline.reporting.tables import format_table
from pipeline.runs.protocol import deployment_metrics, protocol_done


def laps_from(times, violations, standing_first=True):
    out, t = [], 0.0
    for i, (dt, v) in enumerate(zip(times, violations)):
        out.append(Lap(i, t, t + dt, 0.0, v, 6.0, standing_first and i == 0))
        t += dt
    return out


def test_metrics_over_the_first_20_clean_flying_laps():
    rng = np.random.default_rng(0)
    times = list(10.0 + rng.normal(0, 0.05, 30))
    viol = [0] * 30
    viol[0] = 1  # the standing-start lap: not counted at all
    viol[3] = 2  # two violations in one lap
    viol[7] = 1
    laps = laps_from(times, viol)
    m = deployment_metrics(laps, clean_target=20)
    flying = laps[1:]
    clean = [lap for lap in flying if lap.clean][:20]
    t = np.array([lap.time for lap in clean])
    assert m["t_min"] == pytest.approx(t.min()) and m["t_max"] == pytest.approx(t.max())
    assert m["t_mean"] == pytest.approx(t.mean()) and m["sigma"] == pytest.approx(t.std(ddof=1))
    assert m["n_bound"] == 3  # violations up to the 20th clean lap
    assert m["n_laps"] == 22  # 20 clean + 2 dirty flying laps
    assert m["laps_clean"] == 20 and m["complete"]
    # laps after the 20th clean one do not count, even with violations
    laps2 = laps_from(times[:23] + [9.0, 9.0], viol[:23] + [5, 5])
    assert deployment_metrics(laps2)["n_bound"] == 3


def test_stop_rule_and_capped_run():
    laps = laps_from([10.0] * 21, [0] * 21)
    assert not protocol_done(laps[:20], 20, 60)  # 19 clean flying laps
    assert protocol_done(laps, 20, 60)
    hopeless = laps_from([12.0] * 11, [1] * 11)
    assert protocol_done(hopeless, 20, 10)
    m = deployment_metrics(hopeless)
    assert not m["complete"] and m["laps_clean"] == 0 and m["t_min"] is None and m["n_bound"] == 10
    assert "| — |" in format_table([("X", {**m, "verdict": "capped"})])


@pytest.mark.slow
def test_evaluate_cli_writes_summary_laps_and_figures(tmp_path):
    out = subprocess.run([sys.executable, "-m", "pipeline.evaluate", "controller=map", "clean_laps=3", "max_laps=6",
                          f"hydra.run.dir={tmp_path}"], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    s = json.loads((tmp_path / "summary.json").read_text())
    for key in ("t_min", "t_max", "t_mean", "sigma", "n_bound", "n_filter", "n_laps", "laps_clean"):
        assert key in s
    assert s["laps_clean"] == 3 and s["verdict"] == "ok" and 9.0 < s["t_mean"] < 11.0
    rows = (tmp_path / "laps.csv").read_text().splitlines()
    assert rows[0] == "lap,sim_time,wall_time,lap_time,violation,max_speed,standing_start,filter_stops" and len(rows) == 5
    for png in ("trajectory.png", "speed_profile.png", "time_delta.png", "lap_times.png"):
        assert (tmp_path / png).stat().st_size > 10_000
    assert "| MAP |" in out.stdout
    # another run can use this one as its time-delta reference
    ref = subprocess.run([sys.executable, "-m", "pipeline.evaluate", "controller=pp", "clean_laps=2", "max_laps=4",
                          f"reference={tmp_path}", f"hydra.run.dir={tmp_path / 'pp'}"], capture_output=True, text=True, timeout=300)
    assert ref.returncode == 0, ref.stderr
    assert (tmp_path / "pp" / "time_delta.png").is_file()
