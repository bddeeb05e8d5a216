"""Figures of a deployment run (PNG): trajectory coloured by speed, speed and time delta along s
against a reference, lap-time histogram; as in the paper's per-deployment figures."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from envs.laps import Lap  # noqa: E402
from envs.tracks.track import Track  # noqa: E402


@dataclass
class LapProfile:
    """One lap as functions of progress s from the start line: time since the line, speed, path."""

    label: str
    s: np.ndarray
    t: np.ndarray
    v: np.ndarray
    x: np.ndarray
    y: np.ndarray

    def time_at(self, s: np.ndarray) -> np.ndarray:
        return np.interp(s, self.s, self.t)

    def save(self, path: Path) -> None:
        np.savez(path, label=self.label, s=self.s, t=self.t, v=self.v, x=self.x, y=self.y)

    @classmethod
    def load(cls, path: Path) -> "LapProfile":
        d = np.load(path)
        return cls(str(d["label"]), d["s"], d["t"], d["v"], d["x"], d["y"])


def lap_profile(trace: dict[str, np.ndarray], lap: Lap, length: float, label: str) -> LapProfile:
    """Cut one lap out of a per-tick trace (columns t, x, y, v, s) by its start and end times."""
    sel = (trace["t"] >= lap.t_start) & (trace["t"] <= lap.t_end)
    s = np.unwrap(trace["s"][sel], period=length)
    s -= np.round(s[0] / length) * length  # the lap starts at the line: s ~ 0
    keep = np.concatenate([[True], np.diff(s) > 0])  # progress must increase for interpolation
    return LapProfile(label, s[keep], trace["t"][sel][keep] - lap.t_start, trace["v"][sel][keep],
                      trace["x"][sel][keep], trace["y"][sel][keep])


def planned_profile(track: Track) -> LapProfile:
    """The raceline's planned lap: a reference when there is no other run to compare with."""
    rl = track.raceline
    s = np.append(rl.s, track.length)
    v = np.append(rl.vx, rl.vx[0])
    t = np.concatenate([[0.0], np.cumsum(np.diff(s) / (0.5 * (v[1:] + v[:-1])))])
    xy = rl.curve.position(s)
    return LapProfile("raceline plan", s, t, v, xy[:, 0], xy[:, 1])


def save_figure(fig, path: Path) -> Path:
    """Write a figure as PNG and close it."""
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def _track(ax, track: Track) -> None:
    for b in (track.left, track.right):
        ax.plot(*np.vstack([b, b[:1]]).T, color="k", lw=0.8)
    x, y, yaw = track.start_pose
    ax.annotate("", xy=(x + 0.9 * np.cos(yaw), y + 0.9 * np.sin(yaw)), xytext=(x, y),
                arrowprops=dict(arrowstyle="-|>", color="k", lw=1.5))
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def plot_deployment(out: Path, track: Track, best: LapProfile, reference: LapProfile, lap_times: list[float], title: str,
                    clean: bool = True) -> list[Path]:
    """Write trajectory.png, speed_profile.png, time_delta.png, lap_times.png into ``out``."""
    paths = []
    fig, ax = plt.subplots(figsize=(6.5, 6))
    _track(ax, track)
    sc = ax.scatter(best.x, best.y, c=best.v, s=5, cmap="plasma")
    fig.colorbar(sc, ax=ax, label="speed [m/s]")
    ax.set_title(f"{title}: fastest {'clean lap' if clean else 'lap (no clean lap: with violations)'} {best.t[-1]:.2f} s")
    paths.append(save_figure(fig, out / "trajectory.png"))

    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.plot(reference.s, reference.v, color="tab:orange", label=reference.label)
    ax.plot(best.s, best.v, color="tab:blue", label=best.label)
    ax.set_xlabel("s [m]")
    ax.set_ylabel("speed [m/s]")
    ax.legend()
    ax.grid(alpha=0.3)
    ax.set_title(f"{title}: speed profile")
    paths.append(save_figure(fig, out / "speed_profile.png"))

    fig, ax = plt.subplots(figsize=(8, 3.5))
    s = np.linspace(0.0, min(best.s[-1], reference.s[-1]), 400)
    ax.plot(s, best.time_at(s) - reference.time_at(s), color="tab:blue")
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xlabel("s [m]")
    ax.set_ylabel(f"time delta vs {reference.label} [s]")
    ax.grid(alpha=0.3)
    ax.set_title(f"{title}: time delta (below 0 = ahead)")
    paths.append(save_figure(fig, out / "time_delta.png"))

    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.hist(lap_times, bins=min(max(len(lap_times) // 2, 5), 30), color="tab:blue", edgecolor="k")
    ax.set_xlabel("lap time [s]")
    ax.set_ylabel("laps")
    ax.set_title(f"{title}: clean lap times")
    paths.append(save_figure(fig, out / "lap_times.png"))
    return paths


def plot_training(out: Path, events: list[dict], title: str, baseline_best: float | None = None,
                  baseline_label: str = "base controller") -> Path:
    """Lap time of every clean training lap vs wall time, with the base controller's best lap (Fig. 3)."""
    laps = [e for e in events if e["event"] == "lap" and e["clean"] == "1"]
    fig, ax = plt.subplots(figsize=(7, 4))
    if laps:
        t0 = float(events[0]["wall_time"])
        ax.plot([(float(e["wall_time"]) - t0) / 60 for e in laps], [float(e["lap_time"]) for e in laps], "o-", ms=3,
                color="tab:blue", label="clean training laps")
    if baseline_best is not None:
        ax.axhline(baseline_best, color="tab:orange", ls="--", label=f"{baseline_label} best lap {baseline_best:.2f} s")
    ax.set_xlabel("wall time [min]")
    ax.set_ylabel("lap time [s]")
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title(title)
    return save_figure(fig, out / "lap_time_vs_wall_time.png")
