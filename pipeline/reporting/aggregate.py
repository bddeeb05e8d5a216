"""What the reports aggregate from run directories: deployments (per seed and pooled over seeds, the
paper's "combined" rows), training lap times against driving time, and the ablation's metrics over
the last minutes of training.

Runs are grouped into arms: the policy's name (RL-<base> or E2E), plus the algorithm variant and
any other override when these differ between the runs of a sweep; what is left between the runs
of an arm is the seed. Conditions are (track, tires) of the deployment.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from envs.laps import lap_time_stats
from pipeline.runs.config import baseline_config, policy_name
from pipeline.runs.directory import Run, read_laps

# override keys that name a run's condition or seed, or that the arm's name already says
_NOT_ARM = {"seed", "track", "tires", "variant", "experiment", "resume", "controller", "mode", "algo.async",
            "algo.n_step", "algo.hdra"}


@dataclass
class Deployment:
    """One protocol run of a policy or a classical controller, with the clean laps its metrics cover."""

    arm: str
    seed: int
    track: str
    tires: str
    label: str          # "1 battery", "zero-shot", "few-shot"; "baseline" for classical controllers
    metrics: dict
    laps: list[float] = field(default_factory=list)


def algo_label(cfg: dict) -> str:
    """The ablation's names: HDRA+TD3, Async; TD1, Sync; ..."""
    a = cfg["algo"]
    return f"{'HDRA+' if a['hdra'] else ''}TD{a['n_step']}, {'Async' if a['async'] else 'Sync'}"


def arm_labels(runs: list[Run]) -> dict[Path, str]:
    """The arm of each run: policy name, then what else differs between the runs (algorithm, overrides)."""
    cfgs = [r for r in runs if r.config]
    vary_algo = len({algo_label(r.config) for r in cfgs}) > 1
    extra = {r.path: sorted(o for o in r.overrides if _arm_override(o)) for r in cfgs}
    shared = set.intersection(*(set(v) for v in extra.values())) if extra else set()
    labels = {}
    for r in cfgs:
        parts = [policy_name(r.config)] + ([algo_label(r.config)] if vary_algo else [])
        labels[r.path] = ", ".join(parts + [o for o in extra[r.path] if o not in shared])
    # a variant is named where it alone tells two arms apart in one condition (e.g. RL-MAP and RL-MAP on a
    # car the models do not know, both on the C-track); elsewhere the policy name says it
    groups: dict[tuple, set] = {}
    for r in cfgs:
        groups.setdefault(cell(r, labels), set()).add(variant(r))
    for r in cfgs:
        if len(groups[cell(r, labels)]) > 1 and variant(r):
            labels[r.path] += f", {variant(r)}"
    return labels


def variant(run: Run) -> str | None:
    """The run's ``+variant=`` (an experiment's arm), if any."""
    return next((o.split("=", 1)[1] for o in run.overrides if o.lstrip("+").startswith("variant=")), None)


def without_safety(label: str) -> str:
    """An arm's label without its safety setting (which the safety report compares)."""
    return ", ".join(p for p in label.split(", ") if not p.startswith("safety=")) or label


def without_safety_options(label: str) -> str:
    """An arm's label without its safety setting and the filter's options (``safety.penalty=5``): the arm whose
    ``safety=heading`` runs a filter arm is compared against."""
    return ", ".join(p for p in without_safety(label).split(", ") if not p.startswith("safety.")) or label


def cell(run: Run, labels: dict[Path, str]) -> tuple:
    """The arm without its safety setting and options, and the condition (track, tires) of a run."""
    return without_safety_options(labels[run.path]), run.config.get("track", {}).get("name"), run.config.get("tires", {}).get("name")


def battery_counts(run: Run) -> list[dict]:
    """Per battery of a run: its training violations and safety-filter interventions (summary.json; for runs
    from before they were recorded there, counted from events.csv by the battery each event fell in)."""
    batteries = run.summary.get("batteries", [])
    if batteries and all("violations" in b for b in batteries):
        return [{"violations": b["violations"], "interventions": b.get("interventions", 0)} for b in batteries]
    counts = [{"violations": 0, "interventions": 0} for _ in batteries]
    for e in run.events():
        b = _battery_of(run, e)
        if b is not None and e["event"] in ("violation", "safety"):
            counts[batteries.index(b)]["violations" if e["event"] == "violation" else "interventions"] += 1
    return counts


def violation_times(run: Run) -> list[float]:
    """Minutes of driving at each training violation (the safety report's curve)."""
    return sorted(driving_time(run, e) / 60.0 for e in run.events() if e["event"] == "violation")


def _arm_override(override: str) -> bool:
    key = override.split("=")[0].lstrip("+~")
    return key not in _NOT_ARM and not key.startswith("hydra.")


def clean_laps(path: Path, clean_target: int) -> list[float]:
    """Lap times a deployment's metrics cover: its first ``clean_target`` clean flying laps."""
    laps_csv = Path(path) / "laps.csv"
    if not laps_csv.is_file():
        return []
    return [lap.time for lap in read_laps(laps_csv) if lap.clean and not lap.standing_start][:clean_target]


def deployments(runs: list[Run]) -> list[Deployment]:
    """Every policy deployment and every baseline run of the finished runs."""
    labels = arm_labels(runs)
    out = []
    for r in runs:
        if r.status != "done":
            continue
        s, target = r.summary, r.config["deploy_cfg"]["clean_laps"]
        # runs from before batteries were recorded: one deployment in deploy/, one baseline in baseline/
        policies = s.get("deployments") or ([{**s["policy"], "label": "1 battery", "track": s["track"], "dir": "deploy"}]
                                            if "policy" in s else [])
        bases = s.get("baselines") or ([{**s["baseline"], "controller": baseline_config(r.config)["name"],
                                         "track": s["track"], "dir": "baseline"}] if "baseline" in s else [])
        for d in policies:
            out.append(Deployment(labels[r.path], r.config["seed"], d["track"], s["tires"], d["label"], d,
                                  clean_laps(r.path / d["dir"], target)))
        for b in bases:
            out.append(Deployment(b["controller"].upper(), r.config["seed"], b["track"], s["tires"], "baseline", b,
                                  clean_laps(r.path / b["dir"], target)))
    return out


def combined(group: list[Deployment]) -> dict:
    """The paper's "Combined Depl." row: lap-time statistics over all seeds' laps pooled, the
    violations summed, the training time averaged; the verdict says how many runs were capped."""
    capped = sum(d.metrics.get("verdict") == "capped" for d in group)
    ts = [d.metrics["T_min"] for d in group if d.metrics.get("T_min") is not None]
    return {**lap_time_stats([t for d in group for t in d.laps]),
            "n_bound": sum(d.metrics["n_bound"] for d in group), "n_laps": sum(d.metrics["n_laps"] for d in group),
            "n_filter": None if any(d.metrics.get("n_filter") is None for d in group)
            else sum(d.metrics["n_filter"] for d in group),
            "T_min": sum(ts) / len(ts) if ts else None,
            **({"safety": modes.pop(), "interventions": sum(d.metrics.get("interventions", 0) for d in group)}
               if len(modes := {d.metrics.get("safety") for d in group}) == 1 else {}),
            "verdict": "ok" if not capped else f"capped {capped}/{len(group)}"}


def _battery_of(run: Run, event: dict) -> dict | None:
    """The battery an event happened in: the last one started before it (None for runs from before
    batteries were recorded)."""
    wall = float(event["wall_time"])
    before = [b for b in run.summary.get("batteries", []) if b.get("wall_start") is not None and b["wall_start"] <= wall]
    return before[-1] if before else None


def driving_time(run: Run, event: dict) -> float:
    """Seconds of driving of the run when an event happened: the battery's start plus the car's
    clock (each battery starts a fresh car at 0 s)."""
    battery = _battery_of(run, event)
    return (battery["driven_before_s"] if battery else 0.0) + float(event["sim_time"])


def event_track(run: Run, event: dict) -> str:
    battery = _battery_of(run, event)
    return battery["track"] if battery else run.config["track"]["name"]


def last_track(run: Run) -> str:
    """The track of the run's last battery: where its last minutes of training were driven."""
    batteries = run.summary.get("batteries")
    return batteries[-1]["track"] if batteries else run.config["track"]["name"]


def training_laps(run: Run) -> list[tuple[float, float, str]]:
    """(minutes of driving, lap time, track) of every clean training lap (the paper's training curves)."""
    return [(driving_time(run, e) / 60.0, float(e["lap_time"]), event_track(run, e))
            for e in run.events() if e["event"] == "lap" and e["clean"] == "1"]


def training_window(run: Run, minutes: float = 3.0) -> dict:
    """The ablation's metrics over the last ``minutes`` of a run's driving: laps completed, boundary
    violations and the clean laps' times; and the run's driving time to its first clean lap on the
    track of the window."""
    events = run.events()
    driven = 60.0 * run.summary.get("train", {}).get("minutes_driven", 0.0) or max(
        (driving_time(run, e) for e in events), default=0.0)
    last = [e for e in events if driving_time(run, e) > driven - 60.0 * minutes]
    laps = [e for e in last if e["event"] == "lap"]
    firsts = [minutes for minutes, _, track in training_laps(run) if track == last_track(run)]
    return {"n_laps": len(laps), "n_bound": sum(e["event"] == "violation" for e in last),
            "n_filter": sum(e["event"] == "filter" for e in last),
            "laps": [float(e["lap_time"]) for e in laps if e["clean"] == "1"],
            "first_clean_min": min(firsts) if firsts else None}


def window_row(windows: list[dict]) -> dict:
    """One ablation row: lap-time statistics over the seeds' pooled clean laps, laps and violations
    averaged; the range of the seeds' own mean lap times (the spread of Fig. 6's band) and the mean
    driving time to a run's first clean lap over the seeds that drove one."""
    n = max(len(windows), 1)
    means = [sum(w["laps"]) / len(w["laps"]) for w in windows if w["laps"]]
    firsts = [w["first_clean_min"] for w in windows if w.get("first_clean_min") is not None]
    return {**lap_time_stats([t for w in windows for t in w["laps"]]),
            "n_laps_mean": sum(w["n_laps"] for w in windows) / n, "n_bound_mean": sum(w["n_bound"] for w in windows) / n,
            "n_filter_mean": sum(w.get("n_filter", 0) for w in windows) / n,
            "seed_range": max(means) - min(means) if len(means) > 1 else None, "seeds_with_laps": len(means),
            "first_clean_mean": sum(firsts) / len(firsts) if firsts else None, "first_clean_n": len(firsts)}


def learning_points(run: Run) -> list[tuple[float, dict]]:
    """(minutes of driving, deployment metrics) of a run's policy on its own track along its training: the
    policies kept at ``deploy_at_min`` (``summary["snapshots"]``) and the deployment after each battery."""
    track = run.config["track"]["name"]
    points = [(s["minutes"], s) for s in run.summary.get("snapshots", []) if s["track"] == track]
    points += [(d["T_min"], d) for d in run.summary.get("deployments", []) if d["track"] == track and d.get("T_min")]
    return sorted(points, key=lambda p: p[0])


def first_lap_under(run: Run, t_target: float) -> float | None:
    """Minutes of driving to the run's first clean training lap faster than ``t_target`` (the base's t_μ)."""
    return next((minutes for minutes, lap, _ in sorted(training_laps(run)) if lap < t_target), None)


def training_wall_min(run: Run) -> float | None:
    """Wall minutes of a run's batteries (training only, without the deployments)."""
    walls = [b["wall_end"] - b["wall_start"] for b in run.summary.get("batteries", [])
             if b.get("wall_end") is not None and b.get("wall_start") is not None]
    return sum(walls) / 60.0 if walls else None
