#!/usr/bin/env python3
"""Wind benchmark: what learning the head wind in flight saves against flying wind-blind.

The vehicle (6-DOF simulator, PX4's control, closed loop with the mission logic) flies A→B
north into a head wind its config does not know (``environment.wind_speed_mps`` = 0 for the
mission, ``--wind`` for the simulated air, measured at the flight height). Three missions:
``blind`` (mission.learn_wind off), ``learn`` (on) and ``oracle`` (the config knows the wind).
The simulator is deterministic, so one run per λ is the median of any number of repeats.

JSON: one object per λ with energy_j and time_s of each mission, the saving of learning
against blind (% of blind's energy), its time cost (% of blind's time), the gap left to the
oracle, and the learned head wind with when it was announced.
"""

from __future__ import annotations

import argparse
import json

from rtdpd.config import Config, replace_in
from rtdpd.sim import simulate_transport


def bench(lam: float, distance_m: float, wind_mps: float) -> dict[str, object]:
    base = Config()
    # The wind measured at the flight height, so the air flown in is exactly --wind.
    height = base.environment.altitude_m - base.environment.ground_elevation_m
    world = replace_in(base, "environment", wind_speed_mps=wind_mps, wind_height_m=height, wind_from_deg=0.0)
    runs = {
        "blind": simulate_transport(base, lam, distance_m, world=world),
        "learn": simulate_transport(replace_in(base, "mission", learn_wind=True), lam, distance_m, world=world),
        "oracle": simulate_transport(world, lam, distance_m),
    }
    blind, learn, oracle = runs["blind"], runs["learn"], runs["oracle"]
    winds = learn.winds_learned
    return {
        "lambda": lam,
        **{f"{k}_energy_j": round(r.energy_j, 1) for k, r in runs.items()},
        **{f"{k}_time_s": round(r.time_s, 2) for k, r in runs.items()},
        "saving_pct": round(100.0 * (blind.energy_j - learn.energy_j) / blind.energy_j, 2),
        "time_cost_pct": round(100.0 * (learn.time_s - blind.time_s) / blind.time_s, 2),
        "oracle_saving_pct": round(100.0 * (blind.energy_j - oracle.energy_j) / blind.energy_j, 2),
        "learned_headwind_mps": winds[-1][1] if winds else None,
        "learned_at_s": round(winds[0][0], 2) if winds else None,
        "announcements": len(winds),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--distance", type=float, default=250.0)
    ap.add_argument("--wind", type=float, default=5.0, help="head wind the vehicle flies in (m/s)")
    ap.add_argument("--lambdas", default="0.3,0.5,0.7", help="comma-separated λ values")
    args = ap.parse_args()
    rows = [bench(float(x), args.distance, args.wind) for x in args.lambdas.split(",")]
    if args.json:
        print(json.dumps({"distance_m": args.distance, "wind_mps": args.wind, "results": rows}))
        return 0
    print(f"{args.distance:g} m north into a {args.wind:g} m/s head wind the config does not know")
    head = ("λ", "blind kJ", "learn kJ", "oracle kJ", "blind s", "learn s", "oracle s", "saving %", "time %", "wind")
    print("  ".join(f"{h:>9}" for h in head))
    for r in rows:
        vals = [r["lambda"], *(r[f"{k}_energy_j"] / 1000 for k in ("blind", "learn", "oracle"))]  # type: ignore[operator]
        vals += [r[f"{k}_time_s"] for k in ("blind", "learn", "oracle")]
        vals += [r["saving_pct"], r["time_cost_pct"], r["learned_headwind_mps"]]
        print("  ".join(f"{v:>9.2f}" if isinstance(v, float) else f"{v!s:>9}" for v in vals))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
