"""The sweep report's figures (PNG), after the paper's: lap time against driving time per arm and
seed with the baselines' best laps (Fig. 3, 11), the mean over seeds with the min-max band
(Fig. 6), stacked lap-time histograms of deployments, one shade per seed (Fig. 5, 10), cumulative
training violations (safety), deployment t_μ against the minutes of driving the policy had had, and
zero-shot deployments against their base controller per track."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from pipeline.runs.figures import save_figure  # noqa: E402

Curve = list[tuple[float, float]]  # (minutes of driving, clean lap time)


def _colors(names: list[str]) -> dict[str, tuple]:
    cmap = plt.get_cmap("tab10")
    return {n: cmap(i % 10) for i, n in enumerate(names)}


def _finish(fig, ax, path: Path, xlabel: str, ylabel: str, title: str, **legend) -> Path:
    """A one-axes figure's labels, grid, legend (``legend``: its options) and title, saved as ``path``."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    ax.legend(**legend)
    ax.set_title(title)
    return save_figure(fig, path)


def plot_training_curves(path: Path, curves: dict[tuple[str, int, str], Curve], best_laps: dict[str, float],
                         base_of: dict[str, str], title: str) -> Path:
    """One line per run, keyed (arm, seed, run); each baseline's best deployment lap as a dashed line
    in the colour of the arm that learns on top of it (RL-<base> first; grey if none does)."""
    arms = sorted({key[0] for key in curves})
    colors = _colors(arms)
    fig, ax = plt.subplots(figsize=(8, 4.5))
    styles = ["-", "--", ":", "-."]
    for key, curve in sorted(curves.items()):
        if curve:
            x, y = zip(*sorted(curve))
            runs = sorted(k for k in curves if k[0] == key[0])
            ax.plot(x, y, styles[runs.index(key) % 4], marker="o", ms=2, lw=1, color=colors[key[0]],
                    label=key[0] if len(runs) == 1 else f"{key[0]}, seed {key[1]}")
    for base, t in sorted(best_laps.items()):
        arm = f"RL-{base}" if f"RL-{base}" in arms else next((a for a in arms if base_of.get(a) == base), None)
        ax.axhline(t, color=colors[arm] if arm else "grey", ls="--", lw=1.2, alpha=0.8, label=f"{base} best lap {t:.2f} s")
    return _finish(fig, ax, path, "driving time [min] (the car's wall clock)", "clean lap time [s]", title,
                   fontsize=7, ncol=2)


def band(curves: list[Curve], step_min: float = 0.5) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Mean, min and max over seeds on a grid of driving time. A seed's value at a grid point is the
    mean of its clean laps in the step before it, else its last value; a seed counts from its
    first clean lap on (the paper's lines start with the first clean lap)."""
    end = max((x for c in curves for x, _ in c), default=0.0)
    grid = np.arange(step_min, end + step_min, step_min)
    values = np.full((len(curves), len(grid)), np.nan)
    for i, curve in enumerate(curves):
        x = np.array([p[0] for p in curve])
        y = np.array([p[1] for p in curve])
        last = np.nan
        for j, g in enumerate(grid):
            sel = (x > g - step_min) & (x <= g)
            last = y[sel].mean() if sel.any() else last
            values[i, j] = last
    started = ~np.isnan(values).all(axis=0)
    v = values[:, started]
    return grid[started], np.nanmean(v, axis=0), np.nanmin(v, axis=0), np.nanmax(v, axis=0)


def plot_training_band(path: Path, arms: dict[str, list[Curve]], title: str) -> Path:
    """Per arm: the mean lap time over its seeds with the area between their min and max shaded (Fig. 6)."""
    colors = _colors(sorted(arms))
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for arm, curves in sorted(arms.items()):
        x, mean, lo, hi = band(curves)
        if len(x):
            ax.plot(x, mean, color=colors[arm], label=f"{arm} ({len(curves)} seeds)")
            ax.fill_between(x, lo, hi, color=colors[arm], alpha=0.2)
    return _finish(fig, ax, path, "driving time [min]", "clean lap time [s]", title, fontsize=8)


def plot_histograms(path: Path, panels: list[tuple[str, dict[int, list[float]], tuple[str, list[float]] | None]],
                    title: str) -> Path:
    """Stacked histograms of deployment lap times, one panel per policy group, one shade per seed;
    the panel's baseline (name, lap times): its minimum (dashed) and mean (solid) lap time in orange."""
    fig, axes = plt.subplots(len(panels), 1, figsize=(7, 2.6 * len(panels)), sharex=True, squeeze=False)
    every = [t for _, seeds, base in panels for t in [*(t for laps in seeds.values() for t in laps), *(base[1] if base else [])]]
    lo, hi = (min(every), max(every)) if every else (0.0, 1.0)
    bins = np.linspace(lo - 0.05, hi + 0.05, 30) if hi - lo < 0.1 else np.linspace(lo, hi, 30)
    for ax, (name, seeds, base) in zip(axes[:, 0], panels):
        shades = plt.get_cmap("Blues")(np.linspace(0.45, 0.95, max(len(seeds), 1)))
        ax.hist([seeds[s] for s in sorted(seeds)], bins=bins, stacked=True, color=shades[:len(seeds)],
                edgecolor="k", lw=0.4, label=[f"seed {s}" for s in sorted(seeds)])
        if base and base[1]:
            ax.axvline(min(base[1]), color="tab:orange", ls="--", label=f"{base[0]} min")
            ax.axvline(float(np.mean(base[1])), color="tab:orange", ls="-", label=f"{base[0]} mean")
        ax.set_ylabel("laps")
        ax.set_title(name, fontsize=9)
        ax.legend(fontsize=7)
    axes[-1, 0].set_xlabel("lap time [s]")
    fig.suptitle(title)
    return save_figure(fig, path)


def plot_violations(path: Path, panels: dict[str, dict[str, list[tuple[list[float], float]]]], title: str) -> Path:
    """Cumulative training violations against driving time: one panel per arm, one line per run to the end of
    its driving, coloured by its safety setting (``panels[arm][safety]`` = (violation times, minutes driven))."""
    settings = sorted({s for p in panels.values() for s in p})
    colors = _colors(settings)
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.6), squeeze=False)
    for ax, (arm, by_setting) in zip(axes[0], sorted(panels.items())):
        for setting in settings:
            for i, (times, end) in enumerate(by_setting.get(setting, [])):
                ax.step([0.0, *times, max(end, *times, 0.0)], [*range(len(times) + 1), len(times)], where="post",
                        color=colors[setting], lw=1.2, label=f"safety={setting}" if i == 0 else None)
        ax.set_title(arm, fontsize=9)
        ax.set_xlabel("driving time [min]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    axes[0][0].set_ylabel("training violations (cumulative)")
    fig.suptitle(title, fontsize=10)
    return save_figure(fig, path)


def plot_learning(path: Path, arms: dict[str, dict[int, Curve]], base_t: float | None, base: str, title: str) -> Path:
    """Deployment t_μ against the minutes of driving the deployed policy had had: per arm the mean over its
    seeds (line) with their min-max (shaded) and each seed's value (dots); the base controller's t_μ dashed.
    ``arms[arm][seed]`` = [(minutes, t_μ)]; a deployment without clean laps has no point."""
    colors = _colors(list(arms))  # in the caller's order (the table's)
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for arm, seeds in arms.items():
        by_minute: dict[float, list[float]] = {}
        for points in seeds.values():
            for minutes, t in points:
                by_minute.setdefault(round(minutes, 1), []).append(t)
        if not by_minute:
            continue
        x = sorted(by_minute)
        n = len(seeds)
        ax.plot(x, [np.mean(by_minute[m]) for m in x], "-", color=colors[arm], label=f"{arm} ({n} seed{'' if n == 1 else 's'})")
        ax.fill_between(x, [min(by_minute[m]) for m in x], [max(by_minute[m]) for m in x], color=colors[arm], alpha=0.2)
        for m in x:
            ax.plot([m] * len(by_minute[m]), by_minute[m], "o", ms=3, color=colors[arm])
    if base_t is not None:
        ax.axhline(base_t, color="grey", ls="--", lw=1.2, label=f"{base} t_μ {base_t:.2f} s")
    return _finish(fig, ax, path, "driving time of the deployed policy [min]", "deployment t_μ [s]", title, fontsize=8)


def plot_vs_base(path: Path, changes: dict[str, dict[tuple[str, str], float | None]], conditions: list[tuple[str, str]],
                 title: str) -> Path:
    """Per track and tires (one row each), a bar per policy: its t_μ against its base's in per cent (left of zero:
    faster); an x where the policy or the base was capped."""
    policies = sorted(changes)
    colors = _colors(policies)
    fig, ax = plt.subplots(figsize=(8, 0.45 * len(conditions) * max(1, len(policies)) + 1.2))
    height = 0.8 / max(1, len(policies))
    marked = False  # the first x gets the legend's label, whichever policy it belongs to
    for i, p in enumerate(policies):
        y = np.arange(len(conditions)) + (i - (len(policies) - 1) / 2) * height
        values = [changes[p].get(c) for c in conditions]
        ax.barh(y, [0.0 if v is None else v for v in values], height, color=colors[p], label=p)
        capped = [yy for yy, v, c in zip(y, values, conditions) if v is None and c in changes[p]]
        ax.plot([0.0] * len(capped), capped, "x", color="black", ms=7, label="capped" if capped and not marked else None)
        marked = marked or bool(capped)
    ax.axvline(0.0, color="black", lw=0.8)
    ax.set_yticks(np.arange(len(conditions)), [f"{track}, {tires}" for track, tires in conditions])
    ax.invert_yaxis()
    return _finish(fig, ax, path, "t_μ against the base controller [%] (negative: faster)", "", title, fontsize=7)
