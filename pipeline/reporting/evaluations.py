"""A sweep of ``pipeline.evaluate`` runs (``+experiment=generalist_zero_shot``): each policy's deployment beside its
base controller's on the same track and tires, and per policy how many it drove clean and at or below the base."""
from __future__ import annotations

import re
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

from omegaconf import OmegaConf

from pipeline.learner.checkpoint import CHECKPOINT_NAME
from pipeline.reporting.sweep_figures import plot_vs_base
from pipeline.reporting.tables import fmt
from pipeline.runs.directory import CONFIG, FAILURE, SUMMARY, read_json


@dataclass
class Evaluation:
    """One ``pipeline.evaluate`` run directory: its summary (None while it runs, or if it died)."""

    path: Path
    summary: dict | None

    @property
    def condition(self) -> tuple[str, str]:
        return self.summary["track"], self.summary["tires"]

    @property
    def arm(self) -> str:
        """The deployment's name in tables: the classical controller, or the policy with its checkpoint and guard."""
        s = self.summary
        if "policy" not in s:
            return s["controller"].upper()
        settings = " ".join(f"{k}={v}" for k, v in sorted(s.get("safety_settings", {}).items()))
        ckpt = Path(s["policy"])
        name = ckpt.parents[1].name if ckpt.name == CHECKPOINT_NAME else ckpt.name  # a training run's: the run's name
        return f"{s['controller']} {name}, safety={s['safety']}" + (f" {settings}" if settings else "")

    @property
    def base(self) -> str | None:
        """The classical controller the policy's command is added to (E2E: compared with MAP); None for a classical one."""
        s = self.summary
        if "policy" not in s:
            return None
        return "MAP" if s["controller"] == "E2E" else s["controller"].removeprefix("RL-")


def is_evaluation_dir(path: Path) -> bool:
    """An evaluate run directory: Hydra's record of a job (``.hydra/config.yaml``) with evaluate's protocol keys
    and without training's, and none of a training run's own files."""
    hydra_cfg = path / ".hydra" / "config.yaml"
    if not hydra_cfg.is_file() or (path / CONFIG).is_file() or (path / FAILURE).is_file():
        return False
    cfg = OmegaConf.load(hydra_cfg)
    return "clean_laps" in cfg and "minutes" not in cfg


def find_evaluations(root: Path) -> list[Evaluation]:
    """Every evaluate run directory under ``root`` (or ``root`` itself)."""
    root = Path(root)
    dirs = [d for d in [root, *sorted(p for p in root.rglob("*") if p.is_dir())] if is_evaluation_dir(d)]
    return [Evaluation(d, read_json(d / SUMMARY)) for d in dirs]


def _natural(name: str) -> list:
    """Sort key that orders gen_s3_120m before gen_s11_250m (numbers as numbers)."""
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", name)]


def _cell(e: Evaluation) -> str:
    s = e.summary
    stops = f", {s['n_filter']} heading-filter stops" if s.get("n_filter") else ""
    if s["verdict"] == "capped":
        laps = "1 clean lap" if s["laps_clean"] == 1 else f"{s['laps_clean']} clean laps"
        return f"capped: {laps} in {s['n_laps']}, n_bound {s['n_bound']}{stops}"
    return f"{fmt(s['t_mean'])} (n_bound {s['n_bound']}{stops})"


def change(e: Evaluation, base: Evaluation | None) -> float | None:
    """The policy's t_μ against its base's, in per cent (None where either is capped or missing)."""
    if base is None or e.summary["verdict"] != "ok" or base.summary["verdict"] != "ok":
        return None
    return 100.0 * (e.summary["t_mean"] / base.summary["t_mean"] - 1.0)


def evaluations_section(evals: list[Evaluation], out: Path) -> list[str]:
    """The table (a row per track and tires: the base's t_μ, each policy's deployment and its change against the
    base), per policy the count of clean deployments at or below the base with the mean change, and the figure."""
    done = [e for e in evals if e.summary is not None]
    text = ["## Deployments of policies on tracks they never trained on", "",
            "Each cell is one `pipeline.evaluate` run through the paper's protocol (20 violation-free flying laps "
            "within 60, or the verdict capped): t_μ over the clean laps, n_bound the boundary violations on the way, "
            "heading-filter stops where there were any; \"vs base\" is t_μ against the base controller's on the same "
            "track and tires (negative: faster).", ""]
    if len(done) < len(evals):
        text += [f"{len(evals) - len(done)} of {len(evals)} runs have no summary (running, or died): "
                 + ", ".join(str(e.path.name) for e in evals if e.summary is None) + ".", ""]
    by = {(e.condition, e.arm): e for e in done}
    conditions = sorted({e.condition for e in done}, key=lambda c: (c[1], _natural(c[0])))
    bases = sorted({e.arm for e in done if e.base is None})
    policies = sorted({e.arm for e in done if e.base is not None})
    header = ["track", "tires", *[f"{b} t_μ [s]" for b in bases]]
    for p in policies:
        header += [p, "vs base"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    changes: dict[str, dict[tuple[str, str], float | None]] = defaultdict(dict)
    for cond in conditions:
        row = [*cond, *[_cell(by[cond, b]) if (cond, b) in by else "—" for b in bases]]
        for p in policies:
            e = by.get((cond, p))
            if e is None:
                row += ["—", "—"]
                continue
            c = change(e, by.get((cond, e.base)))
            changes[p][cond] = c
            row += [_cell(e), "—" if c is None else f"{c:+.1f} %"]
        lines.append("| " + " | ".join(row) + " |")
    text += lines + [""]
    for p in policies:
        mine = [by[cond, p] for cond in conditions if (cond, p) in by]
        clean = sum(e.summary["verdict"] == "ok" and e.summary["n_bound"] == 0 for e in mine)
        known = [c for c in changes[p].values() if c is not None]
        at_or_below = sum(c <= 0.0 for c in known)
        missing = len(mine) - len(known)
        text += [f"- **{p}**: clean (complete, n_bound 0) on {clean} of {len(mine)}; t_μ at or below the base "
                 f"on {at_or_below} of {len(mine)}"
                 + (f" ({missing} without a comparison: the policy or the base capped, or no base run)" if missing else "")
                 + (f"; mean change against the base over the {len(known)} compared: {sum(known) / len(known):+.1f} %"
                    if known else "") + "."]
    if policies:
        png = plot_vs_base(out / "vs_base.png", {p: changes[p] for p in policies}, conditions,
                           "t_μ against the base controller's, per track and tires")
        text += ["", f"![t_μ against the base]({png.name})"]
    return text + [""]
