"""A sweep's report (``python -m pipeline.report``): the paper's tables as Markdown and its figures as PNG,
from the run directories under a sweep directory; several sweeps combined into one file."""
from __future__ import annotations

import os
import re
import time
from collections import defaultdict
from pathlib import Path

from omegaconf import OmegaConf

from pipeline.reporting import aggregate
from pipeline.reporting.aggregate import Deployment
from pipeline.reporting.evaluations import evaluations_section, find_evaluations
from pipeline.reporting.sweep_figures import plot_histograms, plot_learning, plot_training_band, plot_training_curves, plot_violations
from pipeline.reporting.tables import fmt, format_table
from pipeline.runs.config import baseline_config
from pipeline.runs.directory import Run, find_runs


def sweep_command(root: Path) -> str | None:
    """The command that made the sweep (``pipeline.train`` or ``pipeline.evaluate``), from Hydra's ``multirun.yaml``."""
    f = root / "multirun.yaml"
    if not f.is_file():
        return None
    hydra = OmegaConf.load(f).hydra
    return " ".join([f"python -m pipeline.{hydra.job.name} -m", *hydra.overrides.task])


def runs_table(root: Path, runs: list[Run], labels: dict[Path, str]) -> str:
    lines = ["| run | status | arm | track | tires | seed | T [min] | training laps | training violations | "
             "recovery violations | safety (train / deploy) | interventions | wall [min] | note |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in runs:
        c, s = r.config, r.summary
        t = s.get("train", {})
        events = r.events()
        laps, violations, interventions, recovery = (sum(e["event"] == kind for e in events)
                                                     for kind in ("lap", "violation", "safety", "recovery_violation"))
        logs_recovery = bool(events) and "violations" in events[0]  # events.csv has logged them since ef8802f
        guard = s.get("safety", {"train": "heading", "deploy": "heading"}) if c else None
        if r.failure:
            note = f"{r.failure['error']}: {r.failure['message'].splitlines()[0][:160] if r.failure['message'] else ''}"
        else:
            capped = [d["label"] for d in s.get("deployments", []) if d.get("verdict") == "capped"]
            note = "; ".join((["trainer died"] if t.get("trainer_died") else []) +
                             ([f"capped: {', '.join(capped)}"] if capped else []))
        lines.append(f"| {r.path.relative_to(root) if r.path != root else '.'} | {r.status} | {labels.get(r.path, '—')} | "
                     f"{c.get('track', {}).get('name', '—')} | {c.get('tires', {}).get('name', '—')} | {c.get('seed', '—')} | "
                     f"{fmt(t.get('minutes_driven'), 1)} | {laps if events else '—'} | {violations if events else '—'} | "
                     f"{recovery if logs_recovery else '—'} | "
                     f"{guard['train'] + ' / ' + guard['deploy'] if guard else '—'} | {interventions if events else '—'} | "
                     f"{fmt(t['wall_s'] / 60 if 'wall_s' in t else None, 1)} | "
                     f"{note.replace('|', '/')} |")
    return "\n".join(lines)


def sweep_wall_min(runs: list[Run]) -> float | None:
    """Minutes from the first run's start to the last run's end."""
    starts = [r.summary["started"] for r in runs if "started" in r.summary]
    ends = [r.summary.get("finished", r.summary["started"] + r.summary.get("train", {}).get("wall_s", 0.0))
            for r in runs if "started" in r.summary]
    return (max(ends) - min(starts)) / 60.0 if starts else None


def _policy_names(deps: list[Deployment]) -> dict[tuple[str, str], str]:
    """Row names: the arm, with the deployment's label where an arm was deployed at several stages."""
    labels = defaultdict(set)
    for d in deps:
        labels[d.arm].add(d.label)
    return {(d.arm, d.label): d.arm if len(labels[d.arm]) == 1 else f"{d.arm} ({d.label})" for d in deps}


def _condition(track: str, tires: str) -> str:
    return f"{track}_{tires}"


def deployment_section(deps: list[Deployment], base_of: dict[str, str], out: Path) -> list[str]:
    """Per condition: the table (baselines pooled, policies per seed and combined) and the histograms."""
    text = ["## Deployments", "",
            "The protocol: 20 violation-free flying laps (or the cap); n_bound = boundary violations until then. Combined "
            "rows pool the laps of all seeds (t_min, t_max, t_μ, σ over them), sum n_bound and n_laps and average T "
            "(minutes of training on the deployed track). Baselines are pooled over the runs that deployed them.", ""]
    policies = [d for d in deps if d.label != "baseline"]
    names = _policy_names(policies)
    for track, tires in sorted({(d.track, d.tires) for d in deps}):
        here = [d for d in deps if (d.track, d.tires) == (track, tires)]
        rows, panels, pooled = [], [], {}
        for ctrl in dict.fromkeys(d.arm for d in here if d.label == "baseline"):
            group = [d for d in here if d.label == "baseline" and d.arm == ctrl]
            pooled[ctrl] = [t for d in group for t in d.laps]
            rows.append((f"{ctrl} baseline", {**aggregate.combined(group), "T_min": None}))
        for key in dict.fromkeys((d.arm, d.label) for d in here if d.label != "baseline"):
            group = sorted((d for d in here if (d.arm, d.label) == key), key=lambda d: d.seed)
            name = names[key]
            if len(group) == 1:
                rows.append((name, group[0].metrics))
            else:
                rows += [(f"{name}, seed {d.seed}", d.metrics) for d in group]
                rows.append((f"{name}, combined", aggregate.combined(group)))
            base = base_of.get(key[0], "").upper()
            panels.append((name, {d.seed: d.laps for d in group}, (base, pooled[base]) if base in pooled else None))
        text += [format_table(rows, f"### {track}, {tires} tires"), ""]
        if panels:
            png = plot_histograms(out / f"histograms_{_condition(track, tires)}.png", panels,
                                  f"deployment lap times, {track}, {tires} tires")
            text += [f"![lap-time histograms, {track}, {tires}]({png.name})", ""]
    return text


def window_table(heading: str, arms: dict[str, list[dict]]) -> list[str]:
    """The last-minutes table of one condition: a row per arm from its seeds' windows."""
    lines = [heading,
             "| Run | t_min [s] | t_max [s] | t_μ [s] | σ [s] | n_laps,μ | n_bound,μ | n_filter,μ | seeds | seed range [s] "
             "| first clean [min] |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for arm, ws in sorted(arms.items()):
        m = aggregate.window_row(ws)
        first = f"{m['first_clean_mean']:.1f} ({m['first_clean_n']})" if m["first_clean_n"] else "—"
        seeds = f"{len(ws)}" if m["seeds_with_laps"] == len(ws) else f"{len(ws)} ({m['seeds_with_laps']} with clean laps)"
        lines.append(f"| {arm} | {fmt(m['t_min'])} | {fmt(m['t_max'])} | {fmt(m['t_mean'])} | {fmt(m['sigma'], 3)} | "
                     f"{m['n_laps_mean']:.1f} | {m['n_bound_mean']:.1f} | {m['n_filter_mean']:.1f} | {seeds} | "
                     f"{fmt(m['seed_range'])} | {first} |")
    return lines


def training_section(runs: list[Run], labels: dict[Path, str], deps: list[Deployment], base_of: dict[str, str],
                     out: Path, window_min: float) -> list[str]:
    """Per condition: training curves, the band over seeds, and the last-minutes table."""
    text = ["## Training", "",
            f"Last {window_min:g} minutes of each finished run's driving (the paper's ablation table): t_min, t_max, t_μ, σ over "
            "the clean training laps of all seeds pooled; n_laps (laps completed) and n_bound (boundary violations) "
            "averaged over the seeds (a seed without a clean lap in the window adds none to the lap times: the seeds column "
            "says how many had one); seed range = max − min of the seeds' own t_μ in the window; first clean = minutes "
            "of driving to a run's first clean lap, averaged over the seeds that drove one (their count in brackets). "
            "Curves: clean training laps against driving time (the car's wall clock; the simulator runs faster than "
            "real time).", ""]
    curves: dict[tuple[str, str], dict[tuple[str, int, str], list]] = defaultdict(dict)
    windows: dict[tuple[str, str], dict[str, list[dict]]] = defaultdict(lambda: defaultdict(list))
    for r in runs:
        if r.status != "done":
            continue
        tires = r.config["tires"]["name"]
        for minutes, lap, track in aggregate.training_laps(r):
            curves[(track, tires)].setdefault((labels[r.path], r.config["seed"], str(r.path)), []).append((minutes, lap))
        windows[(aggregate.last_track(r), tires)][labels[r.path]].append(aggregate.training_window(r, window_min))
    for cond in sorted(set(curves) | set(windows)):
        track, tires = cond
        if cond in windows:
            text += ["\n".join(window_table(f"### {track}, {tires} tires: last {window_min:g} min of training",
                                             windows[cond])), ""]
        else:  # only the first track of transfer runs: its curves, no last minutes
            text += [f"### {track}, {tires} tires: training before the transfer", ""]
        best: dict[str, float] = {}
        for d in deps:
            if d.label == "baseline" and (d.track, d.tires) == cond and d.laps:
                best[d.arm] = min(best.get(d.arm, min(d.laps)), min(d.laps))
        if curves.get(cond):
            png = plot_training_curves(out / f"training_{_condition(*cond)}.png", curves[cond], best,
                                       {a: b.upper() for a, b in base_of.items()},
                                       f"clean training laps, {track}, {tires} tires")
            text += [f"![training, {track}, {tires}]({png.name})", ""]
            by_arm = defaultdict(list)
            for (arm, _, _), c in curves[cond].items():
                by_arm[arm].append(c)
            if any(len(c) > 1 for c in by_arm.values()):
                png = plot_training_band(out / f"training_band_{_condition(*cond)}.png", dict(by_arm),
                                         f"mean clean lap time over seeds (min-max shaded), {track}, {tires} tires")
                text += [f"![training band, {track}, {tires}]({png.name})", ""]
    return text


def _spread(x: list[int]) -> str:
    """Mean [min–max] of per-battery counts."""
    return f"{sum(x) / len(x):.1f} [{min(x)}–{max(x)}]" if x else "—"


def safety_section(runs: list[Run], labels: dict[Path, str], deps: list[Deployment], out: Path) -> list[str]:
    """Where a sweep's runs differ in their safety setting: per condition and arm, training violations and
    filter interventions per battery, the drop in violations against ``safety=heading``, the driving time to the
    first clean lap, the deployments; and the cumulative violations over driving time (PNG)."""
    done = [r for r in runs if r.status == "done" and r.path in labels]
    setting = {r.path: r.summary.get("safety", {}).get("train", "heading") for r in done}
    if len(set(setting.values())) < 2:
        return []
    text = ["## Safety", "",
            "Per arm: training boundary violations and safety-filter interventions per battery (mean over the seeds' "
            "batteries, min–max in brackets), the change in violations per battery against the same arm with "
            "safety=heading, minutes of driving to the first clean training lap (mean over seeds), and each "
            "deployment's pooled t_μ with its n_bound and the runs capped.", ""]
    for track, tires in sorted({aggregate.cell(r, labels)[1:] for r in done}):
        here = [r for r in done if aggregate.cell(r, labels)[1:] == (track, tires)]
        arms = sorted({labels[r.path] for r in here}, key=lambda a: (aggregate.without_safety(a), a))
        per_battery = {a: [c for r in here if labels[r.path] == a for c in aggregate.battery_counts(r)] for a in arms}
        lines = [f"### {track}, {tires} tires", "",
                 "| arm | seeds | violations / battery | interventions / battery | vs heading | first clean lap [min] | "
                 "deployments: t_μ [s] (n_bound, capped) |", "|---|---|---|---|---|---|---|"]
        panels: dict[str, dict[str, list[tuple[list[float], float]]]] = defaultdict(lambda: defaultdict(list))
        curve = {r.path: (aggregate.violation_times(r), r.summary.get("train", {}).get("minutes_driven", 0.0)) for r in here}
        copied: set[str] = set()
        key = aggregate.without_safety_options
        for a in arms:
            mine = [r for r in here if labels[r.path] == a]
            counts = per_battery[a]
            v = [c["violations"] for c in counts]
            i = [c["interventions"] for c in counts]
            ref = next((b for b in arms if key(b) == key(a) and "safety=heading" in b), None)
            vs = "—"
            if ref is not None and ref != a and per_battery[ref]:
                r_mean = sum(c["violations"] for c in per_battery[ref]) / len(per_battery[ref])
                vs = f"{100 * (sum(v) / len(v) / r_mean - 1):+.0f} %" if v and r_mean else "—"
            firsts = [w["first_clean_min"] for w in (aggregate.training_window(r) for r in mine)
                      if w["first_clean_min"] is not None]
            shown = []
            for label in dict.fromkeys(d.label for d in deps if d.arm == a and d.label != "baseline"):
                group = [d for d in deps if d.arm == a and d.label == label and (d.track, d.tires) == (track, tires)]
                if group:
                    m = aggregate.combined(group)
                    shown.append(f"{label}: {fmt(m['t_mean'])} ({m['n_bound']}, {m['verdict']})")
            lines.append(f"| {a} | {len(mine)} | {_spread(v)} | {_spread(i)} | {vs} | "
                         f"{fmt(sum(firsts) / len(firsts) if firsts else None, 1)} | {'; '.join(shown) or '—'} |")
            for r in mine:
                panels[aggregate.without_safety(a)][setting[r.path]].append(curve[r.path])
            if ref is not None and aggregate.without_safety(ref) != aggregate.without_safety(a):
                copied.add(aggregate.without_safety(ref))  # a filter arm with options: its panel shows its heading runs
                panels[aggregate.without_safety(a)]["heading"] += [curve[r.path] for r in here if labels[r.path] == ref]
        for arm in copied:  # a heading arm shown beside each filter arm needs no panel of its own
            if set(panels[arm]) == {"heading"}:
                del panels[arm]
        png = plot_violations(out / f"violations_{_condition(track, tires)}.png", panels,
                              f"training violations over driving time, {track}, {tires} tires")
        text += lines + ["", f"![violations, {track}, {tires}]({png.name})", ""]
    return text


def _range(x: list[float], digits: int = 2) -> str:
    """Mean [min–max] of per-seed values."""
    return f"{sum(x) / len(x):.{digits}f} [{min(x):.{digits}f}–{max(x):.{digits}f}]" if x else "—"


def natural(label: str) -> list:
    """Sort key that orders the numbers in arm labels by value (algo.utd=3.2 before algo.utd=12.8)."""
    return [float(p) if i % 2 else p for i, p in enumerate(re.split(r"(\d+(?:\.\d+)?)", label))]


def learning_section(runs: list[Run], labels: dict[Path, str], deps: list[Deployment], base_of: dict[str, str],
                     out: Path) -> list[str]:
    """Where runs deployed their policy along the training (``deploy_at_min``): per condition and arm, the
    driving time to the first clean training lap under the base's t_μ, the deployment t_μ after each number
    of minutes of driving, training violations, updates and training wall time; and t_μ over driving time (PNG)."""
    done = [r for r in runs if r.status == "done" and r.path in labels and r.summary.get("snapshots")]
    if not done:
        return []
    text = ["## Learning over driving time", "",
            "The policy deployed after some minutes of driving (`deploy_at_min`: the weights the trainer had published "
            "then, with the curricula of that moment) and after the battery. Per arm: minutes of driving to the first clean "
            "training lap faster than the base controller's deployment t_μ (mean [min–max] over the seeds that drove one, "
            "their count in brackets); each deployment's t_μ, mean [min–max] over seeds (capped deployments: their clean "
            "laps' t_μ, counted); training violations, updates and the wall time of the batteries (without the deployments; runs "
            "of a sweep that ran side by side shared the cores), means over seeds.", ""]
    for track, tires in sorted({(r.config["track"]["name"], r.config["tires"]["name"]) for r in done}):
        here = [r for r in done if (r.config["track"]["name"], r.config["tires"]["name"]) == (track, tires)]
        arms = sorted({labels[r.path] for r in here}, key=natural)
        bases = {a: base_of[a].upper() for a in arms}
        base_t = {}
        for b in set(bases.values()):
            group = [d for d in deps if d.label == "baseline" and d.arm == b and (d.track, d.tires) == (track, tires)]
            base_t[b] = aggregate.combined(group)["t_mean"] if group else None
        points = {r.path: aggregate.learning_points(r) for r in here}
        minutes = sorted({round(m, 1) for r in here for m, _ in points[r.path]})
        shared = next(iter(set(bases.values()))) if len(set(bases.values())) == 1 else None
        lines = [f"### {track}, {tires} tires", "",
                 f"| arm | seeds | first clean lap < {shared or 'base'} t_μ [min] | "
                 + " | ".join(f"t_μ after {m:g} min [s]" for m in minutes)
                 + " | training violations | updates | training wall [min] |",
                 "|---|---|---|" + "---|" * len(minutes) + "---|---|---|"]
        curves: dict[str, dict[int, list[tuple[float, float]]]] = {}
        for a in arms:
            mine = [r for r in here if labels[r.path] == a]
            t_base = base_t[bases[a]]
            firsts = [f for f in (aggregate.first_lap_under(r, t_base) for r in mine) if f is not None] if t_base else []
            cells = []
            for m in minutes:
                at = [p for r in mine for mm, p in points[r.path] if round(mm, 1) == m]
                capped = sum(p.get("verdict") == "capped" for p in at)
                cells.append(_range([p["t_mean"] for p in at if p.get("t_mean") is not None])
                             + (f", {capped}/{len(at)} capped" if capped else ""))
            curves[a] = {r.config["seed"]: [(mm, p["t_mean"]) for mm, p in points[r.path] if p.get("t_mean") is not None]
                         for r in mine}
            violations = [sum(e["event"] == "violation" for e in r.events()) for r in mine]
            updates = [r.summary["train"]["updates"] for r in mine if r.summary.get("train", {}).get("updates")]
            walls = [w for w in (aggregate.training_wall_min(r) for r in mine) if w is not None]
            lines.append(f"| {a} | {len(mine)} | {_range(firsts, 1)} ({len(firsts)}) | " + " | ".join(cells) +
                         f" | {_spread(violations)} | {fmt(sum(updates) / len(updates) if updates else None, 0)} | "
                         f"{fmt(sum(walls) / len(walls) if walls else None, 1)} |")
        png = plot_learning(out / f"learning_{_condition(track, tires)}.png", curves,
                            base_t.get(shared) if shared else None, shared or "",
                            f"deployment t_μ over driving time, {track}, {tires} tires")
        text += lines + ["", f"![learning over driving time, {track}, {tires}]({png.name})", ""]
    return text


def report(root: Path, out: Path, window_min: float = 3.0, title: str | None = None) -> str:
    """Write ``out/report.md`` and its figures for the run directories under ``root`` (training runs, and
    ``pipeline.evaluate`` runs); returns the Markdown."""
    root = Path(root)
    runs, evals = find_runs(root), find_evaluations(root)
    if not runs and not evals:
        raise ValueError(f"{root}: no run directories (training runs with config.yaml or failure.json, or "
                         "pipeline.evaluate runs) under it")
    out.mkdir(parents=True, exist_ok=True)
    command = sweep_command(root)
    text = [f"# {title or 'Report: ' + str(root)}", "",
            f"Generated by `python -m pipeline.report {root}` on {time.strftime('%Y-%m-%d')}; do not edit by hand.", ""]
    if command:
        text += [f"Sweep: `{command}`", ""]
    if runs:
        text += training_report(root, runs, out, window_min)
    if evals:
        text += evaluations_section(evals, out)
    md = "\n".join(text).rstrip() + "\n"
    (out / "report.md").write_text(md)
    return md


def training_report(root: Path, runs: list[Run], out: Path, window_min: float) -> list[str]:
    """The training runs' part of a report: the runs, their deployments, safety, learning and training sections."""
    labels = aggregate.arm_labels(runs)
    base_of = {labels[r.path]: baseline_config(r.config)["name"] for r in runs if r.path in labels}
    deps = aggregate.deployments(runs)
    status = defaultdict(int)
    for r in runs:
        status[r.status] += 1
    wall = sweep_wall_min(runs)
    text = [f"{len(runs)} run{'' if len(runs) == 1 else 's'}: " + ", ".join(f"{n} {s}" for s, n in sorted(status.items())) +
            (f"; sweep wall time {wall:.0f} min (first start to last end)" if wall is not None else "") + ".", "",
            "## Runs", "", "T = minutes of driving; training laps and violations over all of the run's training "
            "(events.csv); wall = the run's wall time.", "", runs_table(root, runs, labels), ""]
    if deps:
        text += deployment_section(deps, base_of, out)
    text += safety_section(runs, labels, deps, out)
    text += learning_section(runs, labels, deps, base_of, out)
    text += training_section(runs, labels, deps, base_of, out, window_min)
    return text


def combine(parts: list[tuple[str, Path]], markdown: Path, title: str | None = None, command: str = "") -> str:
    """Several sweeps' reports in one Markdown file: each one's headings a level down, its figure
    links relative to ``markdown``; ``command`` is the report command that made it."""
    text = [f"# {title or 'Results'}", ""]
    if command:
        text += [f"Generated by `{command}` on {time.strftime('%Y-%m-%d')}; do not edit by hand.", ""]
    for md, figures in parts:
        rel = os.path.relpath(figures, markdown.parent)
        md = re.sub(r"^#", "##", md, flags=re.MULTILINE)
        text.append(re.sub(r"!\[([^\]]*)\]\(([^)/]+\.png)\)", lambda m, rel=rel: f"![{m[1]}]({rel}/{m[2]})", md))
    return "\n".join(text)


def part(source: Path, out: Path, window_min: float) -> tuple[str, Path]:
    """One section of a combined report: a sweep's report, generated into ``out/<parent>_<name>``, or a
    report generated before (a directory with ``report.md`` and its figures, no runs: run directories
    are large and stay local, their reports are committed), included as it was generated."""
    if (source / "report.md").is_file() and not find_runs(source) and not find_evaluations(source):
        return (source / "report.md").read_text(), source
    dest = out / f"{source.resolve().parent.name}_{source.resolve().name}"
    return report(source, dest, window_min), dest
