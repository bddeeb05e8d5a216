"""A sweep's report, generated, never typed: the paper's tables as Markdown and its figures as PNG.

    python -m pipeline.report sweeps/seeds/<time> [--out DIR] [--window-min 3] [--title ...] [--reading FILE]
    python -m pipeline.report sweeps/*/<time> --out docs/results --markdown RESULTS.md --reading docs/results_reading.md
    python -m pipeline.report docs/results/sweeps_safety sweeps/controllers/<time> --out docs/results ...  # a committed report as it is

Reads every run directory under the sweep directory (``pipeline.runs``) and writes into ``--out``
(default ``<sweep dir>/report``) ``report.md`` (also printed) and the figures it links; with
several sweeps, one subdirectory of ``--out`` each and one Markdown file with all of them (a
directory with a ``report.md`` and no runs, e.g. a committed report of a sweep whose run
directories are gone, goes into it as it was generated):

- runs: status (done, failed with the error, incomplete), arm, condition, seed, driving and wall time;
  the tables and figures below aggregate the done runs;
- deployments per condition (track, tires) in the paper's columns t_min, t_max, t_μ, σ, n_bound, T:
  the baselines pooled over the runs, each policy per seed and combined (laps pooled over seeds,
  violations summed, T averaged), with stacked lap-time histograms per condition (Fig. 5, 10);
- training per condition: clean lap time against driving time per arm and seed with the baselines'
  best laps (Fig. 3, 11), the mean over seeds with the min-max band (Fig. 6), and the ablation's
  table over the last ``--window-min`` minutes of training (n_laps, n_bound, lap-time statistics).
"""
from __future__ import annotations

import argparse
import os
import shlex
import sys
from pathlib import Path

from pipeline.reporting.sweep_report import combine, part, report


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("sweeps", type=Path, nargs="+",
                    help="sweep directories (or any directories with run directories under them); with several, "
                         "also directories of reports generated before (report.md, no runs), included as they are")
    ap.add_argument("--out", type=Path, default=None,
                    help="where report.md and the figures go (default <sweep>/report; with several sweeps, required)")
    ap.add_argument("--markdown", type=Path, default=None, help="the Markdown file (default <out>/report.md)")
    ap.add_argument("--window-min", type=float, default=3.0, help="minutes at the end of training the training table covers")
    ap.add_argument("--title", default=None)
    ap.add_argument("--reading", type=Path, default=None,
                    help="the hand-written reading of these tables (a Markdown file), linked from the report, never copied "
                         "into it: a generated file holds only what its generator computed")
    args = ap.parse_args()
    if len(args.sweeps) > 1 and args.out is None:
        ap.error("--out is required with several sweeps")
    out = args.out or args.sweeps[0] / "report"
    try:
        if len(args.sweeps) == 1:
            md = report(args.sweeps[0], out, args.window_min, args.title)
        else:
            parts = [part(s, out, args.window_min) for s in args.sweeps]
            command = "python -m pipeline.report " + " ".join(shlex.quote(a) for a in sys.argv[1:])
            md = combine(parts, args.markdown or out / "report.md", args.title, command)
    except (FileNotFoundError, ValueError) as e:
        raise SystemExit(f"pipeline.report: {e}") from None
    markdown = args.markdown or out / "report.md"
    if args.reading:
        if not args.reading.is_file():
            raise SystemExit(f"pipeline.report: --reading {args.reading}: no such file")
        md = md.rstrip() + "\n\n" + reading_link(args.reading, markdown) + "\n"
    markdown.parent.mkdir(parents=True, exist_ok=True)
    markdown.write_text(md)
    print(md)


def reading_link(reading: Path, markdown: Path) -> str:
    """The line that points from a generated report to its hand-written reading."""
    rel = os.path.relpath(reading.resolve(), markdown.resolve().parent)
    return f"The reading of these tables (hand-written, it quotes them by section): [{rel}]({rel})."


if __name__ == "__main__":
    main()
