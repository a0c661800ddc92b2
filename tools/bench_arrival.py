#!/usr/bin/env python3
"""Arrival benchmark: whole missions through the daemon and the real MAVSDK on the test vehicle
(PX4's controllers modelled), λ 0.2 / 0.5 / 0.7 × 150 / 250 m, for each airframe.

Per flight, from the vehicle's own track (simulated time): ``overshoot_m`` (largest distance
past B along A→B while the mission flies), ``settle_s`` (first within 0.3 m of B → within
0.3 m and below 0.2 m/s for good), and ``time_vs_simulate`` (transport start → settled, over
the time ``rtdpd simulate`` predicts for the same airframe and controller). Then the worst of
each. Flights run in real time (the daemon's clock is the wall clock): about 40 s each.

    python tools/bench_arrival.py [--json] [--airframe NAME ...] [--lambda L ...] [--distance M ...]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import sys
import tempfile
from pathlib import Path
from typing import Any

from rtdpd.config import Config, load_config
from rtdpd.service.demo import run_demo
from rtdpd.sim import simulate_transport
from rtdpd.sim.vehicle.track import transport_figures


def fly(cfg: Config, lam: float, distance_m: float) -> dict[str, float]:
    tracks: list[list[tuple[Any, ...]]] = []
    with tempfile.TemporaryDirectory(prefix="rtdpd-bench-arrival-") as tmp:
        summary = asyncio.run(
            run_demo(
                cfg, lam, distance_m, Path(tmp), lambda *a, **k: None, vehicle_done=lambda v: tracks.append(v.track)
            )
        )
    if not summary.get("arrived"):
        raise RuntimeError(f"λ {lam} {distance_m:g} m: the mission did not arrive ({summary.get('outcome')})")
    fig = transport_figures(tracks[0], (distance_m, 0.0))
    sim = simulate_transport(cfg, lam, distance_m)
    fig["simulate_s"] = sim.time_s
    fig["time_vs_simulate"] = fig["transport_s"] / sim.time_s
    fig["within_vs_simulate"] = fig["within_s"] / sim.time_s  # first within 0.3 m of B (2-D)
    return fig


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--airframe", nargs="+", default=["f550", "sih_quadx"], help="bundled names or airframe files")
    ap.add_argument("--lambda", dest="lams", nargs="+", type=float, default=[0.2, 0.5, 0.7])
    ap.add_argument("--distance", nargs="+", type=float, default=[150.0, 250.0])
    args = ap.parse_args(argv)
    flights: list[dict[str, Any]] = []
    for name in args.airframe:
        cfg = load_config(None, airframe=name)
        for lam in args.lams:
            for dist in args.distance:
                fig = fly(cfg, lam, dist)
                row = {"airframe": name, "lambda": lam, "distance_m": dist, **{k: round(v, 3) for k, v in fig.items()}}
                flights.append(row)
                if not args.json:
                    print(
                        f"{name:>10} λ {lam:.1f} {dist:5.0f} m: overshoot {row['overshoot_m']:.2f} m, "
                        f"settle {row['settle_s']:.2f} s, transport {row['transport_s']:.1f} s = "
                        f"{row['time_vs_simulate']:.3f} × simulate ({row['simulate_s']:.1f} s); within 0.3 m "
                        f"{row['within_vs_simulate']:.3f} × simulate, sideways {row['side_m']:.2f} m, hold "
                        f"{row['hold_s']:.1f} s, hand-back {row['handback_m']:.2f} m from B",
                        flush=True,
                    )
    # A flight that never settled (NaN) is the worst there is, and stays NaN.
    worst = {
        k: max((f[k] for f in flights), key=lambda x: math.inf if math.isnan(x) else x)
        for k in ("overshoot_m", "settle_s", "time_vs_simulate", "within_vs_simulate", "side_m", "hold_s", "handback_m")
    }
    if args.json:
        clean = json.loads(json.dumps({"flights": flights, "worst": worst}).replace("NaN", "null"))
        print(json.dumps(clean))
    else:
        print("worst: " + ", ".join(f"{k} {v:.3f}" for k, v in worst.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
