"""Peak memory of a training run: the resident set (VmHWM) of its main, acting and training processes, and the
replay buffer's files (allocated on disk as a memmap, only the written rows in use).

    python -m benchmarks.memory [--json] [overrides of conf/train.yaml, e.g. minutes=20]

Runs ``python -m pipeline.train`` (the default command: 20 min of driving, the 1M-transition buffer) as a child
process, reads the pids of its acting and training processes from its log line ``run_async: acting pid [A],
trainer pid T`` and samples ``/proc/<pid>/status`` (VmHWM, the peak resident set) and ``smaps_rollup`` (PSS: shared
pages divided among the processes that map them) every 0.2 s until each exits. RSS counts the shared pages (torch's
libraries) in each process, so a sum of RSS overstates what the run takes; the sum of PSS does not.
"""
from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

PIDS = re.compile(r"acting pid \[(\d+)\], trainer pid (\d+)")


def read_kib(path: str, key: str) -> int | None:
    """A ``key: N kB`` line of a /proc file of a live process, or None once it is gone."""
    try:
        for line in Path(path).read_text().splitlines():
            if line.startswith(key):
                return int(line.split()[1])
    except (FileNotFoundError, ProcessLookupError, PermissionError):
        return None
    return None


def measure(overrides: list[str]) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = Path(tmp) / "run"
        cmd = [sys.executable, "-m", "pipeline.train", f"hydra.run.dir={run_dir}", *overrides]
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        roles: dict[str, int] = {"main": proc.pid}
        peaks: dict[str, int] = {}

        def read_log() -> None:
            for line in proc.stdout:
                m = PIDS.search(line)
                if m:
                    roles.update(acting=int(m[1]), trainer=int(m[2]))

        reader = threading.Thread(target=read_log, daemon=True)
        reader.start()
        t0 = time.time()
        while proc.poll() is None:
            pss = 0
            for role, pid in list(roles.items()):
                for key, path, name in (("VmHWM:", f"/proc/{pid}/status", role), ("Pss:", f"/proc/{pid}/smaps_rollup", None)):
                    kib = read_kib(path, key)
                    if kib is not None and name is not None:
                        peaks[name] = max(peaks.get(name, 0), kib)
                    elif kib is not None:
                        pss += kib
            peaks["pss_total"] = max(peaks.get("pss_total", 0), pss)
            if (run_dir / "learner" / "buffer").is_dir():  # before the files go with the run
                storage = run_dir / "learner" / "buffer" / "storage"
                files = [p for p in storage.rglob("*") if p.is_file()]
                peaks["buffer_apparent"] = sum(p.stat().st_size for p in files) // 1024
                peaks["buffer_on_disk"] = sum(p.stat().st_blocks * 512 for p in files) // 1024
            time.sleep(0.2)
        reader.join(timeout=5)
        if proc.returncode != 0:
            raise SystemExit(f"benchmarks.memory: {' '.join(cmd)} exited {proc.returncode}")
    mib = {k: round(v / 1024, 1) for k, v in peaks.items()}
    return {"overrides": overrides, "wall_s": round(time.time() - t0, 1), "peak_rss_mib": {
        k: mib.get(k) for k in ("main", "acting", "trainer")},
        "acting_plus_trainer_mib": round(mib.get("acting", 0) + mib.get("trainer", 0), 1),
        "peak_pss_all_mib": mib.get("pss_total"),
        "buffer_apparent_mib": mib.get("buffer_apparent"), "buffer_on_disk_mib": mib.get("buffer_on_disk")}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("overrides", nargs="*", help="Hydra overrides of conf/train.yaml")
    args = ap.parse_args()
    out = measure(args.overrides)
    if args.json:
        print(json.dumps(out))
    else:
        p = out["peak_rss_mib"]
        print(f"peak RSS: main {p['main']} MiB, acting {p['acting']} MiB, trainer {p['trainer']} MiB "
              f"(acting + trainer {out['acting_plus_trainer_mib']} MiB; "
              f"PSS of all three at most {out['peak_pss_all_mib']} MiB); replay buffer files "
              f"{out['buffer_apparent_mib']} MiB allocated, {out['buffer_on_disk_mib']} MiB on disk; {out['wall_s']} s")


if __name__ == "__main__":
    main()
