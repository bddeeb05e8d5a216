"""The plain gymnasium driving env and the Hydra drive entry point."""
from __future__ import annotations

import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import envs  # noqa: F401  (registers f1tenth/Drive-v0)


def test_registered_and_passes_gymnasium_check():
    env = gym.make("f1tenth/Drive-v0")
    check_env(env.unwrapped, skip_render_check=True)
    obs, _ = env.reset(seed=0)
    assert obs["scan"].shape == (1080,)
    total = 0.0
    for _ in range(40):
        obs, r, term, trunc, info = env.step(np.array([0.0, 2.0], np.float32))
        total += r
    assert 0.5 < total < 2.0  # ~1 s of driving towards 2 m/s from standstill
    env.close()


def test_leaving_the_track_terminates():
    env = gym.make("f1tenth/Drive-v0", lidar=False)
    env.reset(seed=0)
    for _ in range(400):
        _, _, term, _, _ = env.step(np.array([0.4, 4.0], np.float32))
        if term:
            break
    assert term


def run(*args):
    return subprocess.run([sys.executable, "-m", "pipeline.drive", *args], capture_output=True, text=True, timeout=300)


@pytest.mark.slow
def test_drive_cli_prints_lap_times_and_writes_laps_csv(tmp_path):
    out = run("laps=2", f"hydra.run.dir={tmp_path}")
    assert out.returncode == 0, out.stderr
    assert "lap 2:" in out.stdout and "clean" in out.stdout
    assert (tmp_path / "laps.csv").read_text().count("\n") == 3


@pytest.mark.slow
def test_drive_cli_unknown_controller_and_tires_are_clear_errors(tmp_path):
    out = run("controller=nope", f"hydra.run.dir={tmp_path}")
    assert out.returncode != 0 and "Could not find 'controller/nope'" in out.stderr
    out = run("+tires.file=/no/such/tires.yaml", f"hydra.run.dir={tmp_path}")
    assert out.returncode != 0 and "tire parameter file not found: /no/such/tires.yaml" in out.stderr
