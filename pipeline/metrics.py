"""The paper's deployment metrics over a list of laps (Section 4: 20 violation-free laps)."""
from __future__ import annotations

import numpy as np

from envs.laps import Lap

METRIC_KEYS = ("t_min", "t_max", "t_mean", "sigma", "n_bound", "n_laps", "laps_clean")


def protocol_done(laps: list[Lap], clean_target: int, max_laps: int) -> bool:
    """Stop rule: ``clean_target`` clean flying laps, or ``max_laps`` flying laps in total."""
    flying = [lap for lap in laps if not lap.standing_start]
    return sum(lap.clean for lap in flying) >= clean_target or len(flying) >= max_laps


def deployment_metrics(laps: list[Lap], clean_target: int = 20) -> dict:
    """t_min, t_max, t_mean, sigma over the first ``clean_target`` clean flying laps; n_bound is the
    number of boundary violations up to the last of them, n_laps the flying laps driven until then.

    The standing-start lap is not a flying lap and is left out. ``sigma`` is the sample standard
    deviation. With fewer clean laps than the target the statistics cover those there are and
    ``complete`` is False: the run hit its lap cap.
    """
    flying = [lap for lap in laps if not lap.standing_start]
    clean_idx = [i for i, lap in enumerate(flying) if lap.clean][:clean_target]
    upto = flying[: clean_idx[-1] + 1] if len(clean_idx) == clean_target else flying
    times = [flying[i].time for i in clean_idx]
    return {**lap_time_stats(times), "n_bound": int(sum(lap.violations for lap in upto)), "n_laps": len(upto),
            "laps_clean": len(times), "complete": len(times) == clean_target}


def lap_time_stats(times: list[float]) -> dict:
    """t_min, t_max, t_mean and the sample standard deviation sigma of some lap times (None where undefined)."""
    t = np.asarray(times, dtype=float)
    return {"t_min": float(t.min()) if len(t) else None, "t_max": float(t.max()) if len(t) else None,
            "t_mean": float(t.mean()) if len(t) else None, "sigma": float(t.std(ddof=1)) if len(t) > 1 else None}
