#!/usr/bin/env python3
"""Simulator benchmark: a 250 m transport (λ = 0.5, default airframe) in closed loop.

``realtime_factor`` is simulated seconds per wall-clock second (median of the runs);
``--json`` prints one object.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics

from rtdpd.config import Config
from rtdpd.sim import simulate_transport


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--runs", type=int, default=5)
    args = ap.parse_args()
    cfg = Config()
    simulate_transport(cfg, 0.5, 20.0)  # warm the planner tables
    runs = [simulate_transport(cfg, 0.5, 250.0) for _ in range(max(1, args.runs))]
    factors = [r.time_s / r.wall_s for r in runs]
    steps_per_s = [r.time_s / cfg.sim.dt_s / r.wall_s for r in runs]
    result = {
        "realtime_factor": round(statistics.median(factors), 1),
        "realtime_factor_min": round(min(factors), 1),
        "wall_s_median": round(statistics.median(r.wall_s for r in runs), 3),
        "sim_time_s": round(runs[0].time_s, 2),
        "rk4_steps_per_s": round(statistics.median(steps_per_s)),
        "dt_s": cfg.sim.dt_s,
        "runs": len(runs),
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version()},
    }
    if args.json:
        print(json.dumps(result))
    else:
        print(
            f"250 m transport, {runs[0].time_s:.1f} s simulated at dt = {cfg.sim.dt_s * 1e3:g} ms: "
            f"median {result['wall_s_median']:.2f} s wall, {result['realtime_factor']:.0f}x real time "
            f"(slowest run {result['realtime_factor_min']:.0f}x) over {len(runs)} runs"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
