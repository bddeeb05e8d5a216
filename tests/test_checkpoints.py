"""Checkpoints survive interrupted writes: a kill or a full disk at any byte of a write leaves a
checkpoint that loads (the one before), and a run directory that cannot be written is refused."""
from __future__ import annotations

import errno
import os
import subprocess
import sys

import pytest
import torch

from collectors.run_lock import RunDirBusy, RunDirLock
from losses import make_sac
from losses.config import SACConfig
from pipeline.learner.checkpoint import CheckpointError, load_checkpoint, previous, read_checkpoint, save_checkpoint
from rl_env.factory import default_config


def learner(seed: int):
    torch.manual_seed(seed)
    return make_sac(SACConfig.from_mapping(default_config()["sac"]), 129)


def weights(actor) -> torch.Tensor:
    return torch.cat([p.detach().flatten() for p in actor.parameters()])


def test_a_cut_short_or_empty_checkpoint_falls_back_to_the_previous_one(tmp_path):
    path = tmp_path / "checkpoint.pt"
    first, second = learner(1), learner(2)
    save_checkpoint(path, *first, None, {"n": 1})
    save_checkpoint(path, *second, None, {"n": 2})
    assert read_checkpoint(path)["config"] == {"n": 2} and previous(path).is_file()
    for size in (0, 1, path.stat().st_size // 2, path.stat().st_size - 1):
        with open(path, "r+b") as f:
            f.truncate(size)
        actor = learner(3)[0]
        assert load_checkpoint(path, actor=actor)["config"] == {"n": 1}  # the one before
        assert torch.equal(weights(actor), weights(first[0]))
    previous(path).write_bytes(b"")
    with pytest.raises(CheckpointError, match="no readable checkpoint in .*checkpoint.pt: .*checkpoint.prev.pt"):
        read_checkpoint(path)


def test_a_loaded_checkpoint_keeps_this_runs_target_entropy_and_gamma(tmp_path):
    """init_from a pretrained checkpoint with sac.target_entropy / sac.gamma of its own: the networks and the
    entropy coefficient come from the checkpoint, the settings from the run (they were silently overwritten)."""
    path = tmp_path / "checkpoint.pt"
    actor, loss, updater = learner(1)
    with torch.no_grad():
        loss.log_alpha.fill_(-2.6)
    save_checkpoint(path, actor, loss, updater, None, {"n": 1})
    sac = {**default_config()["sac"], "target_entropy": -8.0, "gamma": 0.9}
    actor2, loss2, _ = make_sac(SACConfig.from_mapping(sac), 129)
    load_checkpoint(path, actor=actor2, loss=loss2)
    assert float(loss2.target_entropy) == -8.0 and float(loss2.value_estimator.gamma) == pytest.approx(0.9)
    assert float(loss2.log_alpha) == pytest.approx(-2.6) and torch.equal(weights(actor2), weights(actor))


def test_a_full_disk_during_a_write_keeps_the_last_checkpoint(tmp_path, monkeypatch):
    path = tmp_path / "checkpoint.pt"
    actor, loss, updater = learner(1)
    save_checkpoint(path, actor, loss, updater, None, {"n": 1})
    real_save = torch.save

    def full_disk(_obj, f, *a, **k):
        real_save({"partial": True}, f)  # some bytes reached the file, then the disk was full
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(torch, "save", full_disk)
    with pytest.raises(OSError, match="No space left"):
        save_checkpoint(path, *learner(2), None, {"n": 2})
    monkeypatch.setattr(torch, "save", real_save)
    assert read_checkpoint(path)["config"] == {"n": 1}  # the last good one, untouched


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only directories")
def test_a_read_only_run_directory_is_refused(tmp_path):
    tmp_path.chmod(0o555)
    try:
        with pytest.raises(RunDirBusy, match="cannot lock the run directory"):
            RunDirLock(tmp_path).acquire()
    finally:
        tmp_path.chmod(0o755)


@pytest.mark.slow
def test_resume_of_a_run_directory_that_cannot_be_written_is_one_line(tmp_path):
    """As root (CI) the directory itself stays writable, so the lock file is made unwritable instead."""
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.yaml").write_text("seed: 0\n")
    (run / "run.lock").mkdir()  # not a file: it cannot be opened for writing, even by root
    out = subprocess.run([sys.executable, "-m", "pipeline.train", f"resume={run}", f"hydra.run.dir={tmp_path / 'h'}"],
                         capture_output=True, text=True, timeout=120)
    err = [line for line in (out.stdout + out.stderr).splitlines() if line.startswith("pipeline.train:")]
    assert out.returncode != 0 and len(err) == 1 and "cannot lock the run directory" in err[0], out.stderr[-2000:]
    assert "Traceback" not in out.stdout + out.stderr
