#!/usr/bin/env python3
"""Daemon benchmark: a whole 250 m mission at 20 Hz through the real MAVSDK and the test
vehicle, measured on the daemon's own set-point sends (MAVSDK's automatic re-sends would
hide a stalled daemon) and on the vehicle's side.

JSON keys: setpoint_gap_ms_max, setpoint_gap_ms_p99, vehicle_gap_ms_max,
replan_latency_ms_max (crossing detected -> new set-point sent), rss_mb, cpu_percent.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import resource
import tempfile
import time
from pathlib import Path

from rtdpd.config import Config
from rtdpd.service.demo import run_demo


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--distance", type=float, default=250.0)
    ap.add_argument("--lambda", dest="lam", type=float, default=0.7)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="rtdpd-bench-") as tmp:
        wall0, cpu0 = time.monotonic(), time.process_time()
        summary = asyncio.run(run_demo(Config(), args.lam, args.distance, Path(tmp), lambda *a, **k: None))
        wall, cpu = time.monotonic() - wall0, time.process_time() - cpu0
    sp = summary.get("setpoints", {})
    result = {
        "setpoint_gap_ms_max": round(sp.get("gap_ms_max", math.nan), 2),
        "setpoint_gap_ms_p99": round(sp.get("gap_ms_p99", math.nan), 2),
        "setpoint_gap_ms_median": round(sp.get("gap_ms_median", math.nan), 2),
        "setpoint_sends": sp.get("sends"),
        "vehicle_gap_ms_max": summary.get("vehicle_setpoint_gap_ms_max"),
        "replan_latency_ms_max": summary.get("replan_latency_ms_max"),
        "rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, 1),
        "cpu_percent": round(100.0 * cpu / wall, 1),
        "mission_time_s": summary.get("time_s"),
        "remaining_m": summary.get("remaining_m"),
        "note": "rss and cpu are the whole process: test vehicle (physics + MAVLink) and daemon",
    }
    if args.json:
        print(json.dumps(result))
    else:
        for k, v in result.items():
            print(f"{k:>24}: {v}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
