"""How a command reports bad input: one line on stderr naming the problem, exit status 2, no
traceback, and no empty run directory left behind by a run that never started."""
from __future__ import annotations

import sys
import time
from pathlib import Path

from hydra.errors import HydraException
from omegaconf.errors import OmegaConfBaseException

from collectors.run_lock import RunDirBusy
from envs.tracks import TrackFileError
from envs.world import ConfigError
from pipeline.learner.checkpoint import CheckpointError

# errors of the input (config, files, command line): one line on stderr, exit status 2, no traceback
INPUT_ERRORS = (ConfigError, TrackFileError, ValueError, FileNotFoundError, HydraException, OmegaConfBaseException,
                RunDirBusy, CheckpointError)
STARTED = time.time()  # before Hydra creates the run directory: what main may remove is younger
HYDRA_FILES = {"config.yaml", "hydra.yaml", "overrides.yaml"}


def one_line(e: BaseException) -> str:
    """An exception's message on one line (Hydra's and OmegaConf's run over several)."""
    lines = [ln.strip() for ln in str(e).splitlines()]
    if "Config search path:" in lines:  # Hydra's missing-config message ends with its search path
        lines = lines[:lines.index("Config search path:")]
    return " ".join(ln for ln in lines if ln) or type(e).__name__


def input_error(e: BaseException, command: str = "pipeline.train") -> None:
    """Report a bad input the way a command does, and exit with status 2."""
    print(f"{command}: {one_line(e)}", file=sys.stderr)
    raise SystemExit(2)


def remove_unused_run_dir(run_dir: Path) -> None:
    """Remove the directory Hydra created for this run when the run never started: only Hydra's own
    files in it (``.hydra/`` and an empty log), none older than this process."""
    try:
        entries = list(run_dir.iterdir())
        hydra_dir = run_dir / ".hydra"
        log_files = [p for p in entries if p.suffix == ".log" and p.is_file()]
        hydra_files = list(hydra_dir.iterdir()) if hydra_dir.is_dir() else []
        if (any(p not in (hydra_dir, *log_files) for p in entries) or any(p.stat().st_size for p in log_files)
                or any(p.name not in HYDRA_FILES or not p.is_file() for p in hydra_files)
                or any(p.stat().st_mtime < STARTED - 1.0 for p in [run_dir, *log_files, *hydra_files])):
            return
        for p in hydra_files + log_files:
            p.unlink()
        if hydra_dir.is_dir():
            hydra_dir.rmdir()
        run_dir.rmdir()
    except OSError:
        pass  # leave it: removing it is a courtesy, not part of the run


