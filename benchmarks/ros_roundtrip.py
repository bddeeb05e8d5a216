"""ROS 2 round trip over real DDS (Fast DDS on loopback): the simulator bridge publishes odometry
(50 Hz) and scans (40 Hz), the ROS car receives them and a Pure Pursuit controller on it sends drive
commands back at 40 Hz. Reports per topic the messages received, the missing ones (gaps in the
publisher's stamp grid; for commands: published vs received by the sim node) and the latency
(receipt time minus header stamp; both ends share the machine's clock).

    bash scripts/netns.sh .venv/bin/python -m benchmarks.ros_roundtrip [--seconds 20] [--json]

Refuses to run unless DDS traffic stays on loopback (see envs.ros.runtime.check_private_network).
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def start_sim_node(*overrides: str, domain_id: int, stats: Path | None = None) -> subprocess.Popen:
    """``python -m envs.ros.sim_node`` in a subprocess on ``domain_id`` (stdout/stderr to a temp file)."""
    args = [sys.executable, "-m", "envs.ros.sim_node", f"env.ros.domain_id={domain_id}", *overrides]
    if stats is not None:
        args.append(f"stats={stats}")
    log = tempfile.TemporaryFile(mode="w+")
    proc = subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT, text=True)
    proc.log = log  # type: ignore[attr-defined]  # read by stop_sim_node on failure
    return proc


def stop_sim_node(proc: subprocess.Popen, timeout: float = 15.0) -> str:
    """SIGTERM, wait, return the node's output; raise if it did not exit cleanly."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
    proc.log.seek(0)  # type: ignore[attr-defined]
    out = proc.log.read()  # type: ignore[attr-defined]
    if proc.returncode not in (0, 128 + signal.SIGTERM):
        raise RuntimeError(f"sim node exited with {proc.returncode}:\n{out[-3000:]}")
    return out


def _topic(arrivals: np.ndarray, period: float) -> dict:
    """Count, loss (gaps in the publisher's stamp grid) and latency of (stamp, age) arrivals."""
    stamps = np.unique(arrivals[:, 0])
    missing = int(np.maximum(np.round(np.diff(stamps) / period) - 1, 0).sum())
    a = 1e3 * arrivals[:, 1]
    return {"received": len(stamps), "missing": missing, "median_ms": float(np.median(a)),
            "p99_ms": float(np.percentile(a, 99)), "max_ms": float(a.max())}


def measure(seconds: float = 20.0, domain_id: int = 42, odom_rate_hz: float = 50.0, scan_rate_hz: float = 40.0,
            control_rate_hz: float = 40.0, qos: dict | None = None) -> dict:
    """Run the sim node and a PP-driven ROS car for ``seconds``; counts and latencies per topic.

    ``qos``: the car's QoS (``env.ros.qos`` entries; default conf/env/ros.yaml's: best effort, keep
    last 5 for odometry and scans, which drops the oldest samples when the car's process lags).
    """
    from controllers.pure_pursuit import PurePursuit
    from envs.ros.car import RosCar
    from envs.ros.config import RosConfig
    from envs.ros.runtime import check_private_network
    from envs.sim import VehicleParams, load_tires
    from envs.tracks import load_track

    check_private_network()
    track = load_track("c_track", tires=load_tires("turbo"))
    with tempfile.TemporaryDirectory() as tmp:
        stats_file = Path(tmp) / "stats.json"
        sim = start_sim_node(f"odom_rate_hz={odom_rate_hz}", f"scan_rate_hz={scan_rate_hz}", domain_id=domain_id,
                             stats=stats_file)
        try:
            # a 1 s staleness limit: this measures the transport; a scheduling hiccup of a loaded
            # machine shows in the latency percentiles instead of stopping the measurement
            cfg = RosConfig.from_mapping({"domain_id": domain_id, "wait_for_data_s": 60.0, "stale_odom_s": 1.0,
                                          "qos": qos or {}})
            car = RosCar(cfg, VehicleParams())
        except BaseException:
            print(stop_sim_node(sim)[-3000:], file=sys.stderr)
            raise
        try:
            controller = PurePursuit(track.raceline)
            time.sleep(0.5)  # let discovery settle in both directions before counting
            for q in car.arrivals.values():
                q.clear()
            pub0 = car.published
            dt, t_next = 1.0 / control_rate_hz, car.now()
            t_end = t_next + seconds
            while t_next < t_end:
                car.send(*controller(car.state(), car.scan()))
                t_next += dt
                car.advance_to(t_next)
            arrivals = {k: np.array(v).reshape(-1, 2) for k, v in car.arrivals.items()}
            car.stop()
            sent = car.published - pub0
        finally:
            car.close()
            time.sleep(0.3)  # the final stop's delivery, then count
            stop_sim_node(sim)
        sim_stats = json.loads(stats_file.read_text())
    return {
        "seconds": seconds,
        "odom": _topic(arrivals["odom"], 1.0 / odom_rate_hz),
        "scan": _topic(arrivals["scan"], 1.0 / scan_rate_hz),
        "drive": {"sent": sent, "total_sent": car.published, "received_by_sim": sim_stats["commands"],
                  "median_ms": sim_stats.get("command_latency_median_ms"),
                  "p99_ms": sim_stats.get("command_latency_p99_ms")},
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, load {os.getloadavg()[0]:.2f}",
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--domain-id", type=int, default=42)
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args()
    r = measure(args.seconds, args.domain_id)
    if args.json:
        print(json.dumps(r, indent=1))
        return
    for topic in ("odom", "scan", "drive"):
        m = r[topic]
        count = (f"{m['received']} received, {m['missing']} missing" if topic != "drive"
                 else f"{m['received_by_sim']}/{m['total_sent']} received")
        print(f"{topic:5s} {count}, latency median {m['median_ms']:.2f} ms, p99 {m['p99_ms']:.2f} ms")
    print(r["machine"])


if __name__ == "__main__":
    main()
