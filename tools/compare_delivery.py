#!/usr/bin/env python3
"""The same delivery flown twice: by the daemon on the test vehicle (the real MAVSDK over
loopback, the serial EPM on a pty dropping the payload from the vehicle at B; real time) and by
``rtdpd.sim.delivery.simulate_delivery`` (simulated time); prints each leg's time and energy
side by side and their ratios (simulated / daemon), or all of it as JSON with ``--json``.

The issue's check: ``--distance 250 --lambda 0.7 --release-at-goal --return``, each leg's time and
energy within 3 % (``--tolerance``); the exit status is 1 when a ratio is outside it.

The daemon counts wall seconds; the test vehicle paces its simulation on the wall clock but slows
down when its thread is starved (a loaded machine), so a loaded run shows daemon legs longer (and
their energy, integrated over wall time, larger) than the vehicle flew. Each leg is also reported on
the vehicle's own clock (``*_vehicle_clock``: mapped through the set-points it received, which carry
both clocks) with the leg's pace; ``--vehicle-clock`` judges by those.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

PAYLOAD_KG = 0.586  # Table 1's cube
FIELDS = ("time_s", "arrived_after_s", "energy_measured_j", "energy_predicted_j")


async def fly_daemon(tmp: Path, args: argparse.Namespace) -> tuple[dict[str, Any], Any]:
    """The delivery through the daemon on the test vehicle: its summary and the bench's config."""
    from fault_scenarios import Bench  # tests/: the daemon, its socket and the test vehicle in this process

    from rtdpd.sim.epm import SimulatedEpm

    port = tmp / "ttyACM0"
    gripper = {"backend": "serial", "port": str(port), "reply_timeout_s": 0.5, "reopen_interval_s": 0.0}
    b = Bench(tmp, overrides={"gripper": gripper, "payload": {"mass_kg": args.payload_kg}}, echo=False)
    hooks = {"on_release": b.vehicle.drop_payload, "on_grab": b.vehicle.attach_payload}
    with SimulatedEpm(port, b.cfg.gripper, held=True, **hooks):
        async with b:
            req: dict[str, Any] = {"cmd": "mission.start", "lambda": args.lam, "goal": [args.distance, 0.0],
                                   "takeoff": True, "release_at_goal": args.release_at_goal,
                                   "return": args.return_home, "land": args.land}  # fmt: skip
            if args.lambda_return is not None:
                req["lambda_return"] = args.lambda_return
            wall0, sim0 = time.monotonic(), b.vehicle.sim_s
            reply = await b.request(req)
            if not reply.get("ok"):
                raise SystemExit(f"the daemon refused the mission: {reply}")
            run = b.daemon.run
            deadline = time.monotonic() + args.max_s
            await asyncio.sleep(1.0)
            while b.daemon.sm.active or b.daemon.last_summary is None:
                if time.monotonic() > deadline:
                    raise SystemExit(f"the daemon's delivery did not end within {args.max_s:g} s")
                await asyncio.sleep(0.1)
            summary = b.daemon.last_summary
            # The test vehicle paces its simulation on the wall clock but slows down when its thread is
            # starved (a loaded machine): the daemon's times are wall time, the vehicle flew less sim time.
            pace = (b.vehicle.sim_s - sim0) / max(time.monotonic() - wall0, 1e-9)
            setpoints = b.vehicle.setpoints_since(wall0)
    assert summary is not None and run is not None
    wall = [sp.wall_s for sp in setpoints]
    sim = [sp.sim_s for sp in setpoints]
    for fig, leg in zip(summary["legs"], run.legs, strict=True):
        if leg.ended_s is not None and len(wall) > 1:  # the leg on the vehicle's own clock
            span = float(np.interp(leg.ended_s, wall, sim) - np.interp(leg.started_s, wall, sim))
            fig["vehicle_time_s"] = round(span, 3)
            fig["vehicle_pace"] = round(span / max(leg.ended_s - leg.started_s, 1e-9), 4)
    return summary | {"vehicle_pace": round(pace, 4)}, b.cfg


def fly_sim(cfg: Any, args: argparse.Namespace) -> dict[str, Any]:
    from rtdpd.sim.delivery import simulate_delivery

    result = simulate_delivery(
        cfg, distance_m=args.distance, lam=args.lam, release_at_goal=args.release_at_goal, return_home=args.return_home,
        land=args.land, lambda_return=args.lambda_return, takeoff_altitude_m=cfg.service.takeoff_altitude_m,
    )  # fmt: skip
    return result.to_json()


def ratios(daemon: dict[str, Any], sim: dict[str, Any]) -> list[dict[str, Any]]:
    """Per leg and figure: the daemon's, the simulator's and their ratio; ``*_vehicle_clock`` the daemon's
    time and measured energy on the test vehicle's clock (wall seconds times the vehicle's pace in the leg)."""
    rows = []
    for d_leg, s_leg in zip(daemon["legs"], sim["legs"], strict=False):
        row: dict[str, Any] = {"leg": d_leg["leg"], "vehicle_pace": d_leg.get("vehicle_pace")}
        pace = d_leg.get("vehicle_pace")
        on_vehicle = {"time_s_vehicle_clock": d_leg.get("vehicle_time_s"),
                      "energy_measured_j_vehicle_clock": None if pace is None or d_leg["energy_measured_j"] is None
                      else round(d_leg["energy_measured_j"] * pace, 1)}  # fmt: skip
        for f in (*FIELDS, *on_vehicle):
            d = on_vehicle[f] if f in on_vehicle else d_leg.get(f)
            s = s_leg.get(f.removesuffix("_vehicle_clock"))
            row[f] = {"daemon": d, "sim": s, "ratio": round(s / d, 4) if d and s is not None else None}
        rows.append(row)
    return rows


def within(rows: list[dict[str, Any]], fields: tuple[str, str], tolerance: float) -> bool:
    got = [r[f]["ratio"] for r in rows for f in fields]
    return bool(got) and all(x is not None and abs(x - 1.0) <= tolerance for x in got)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--distance", type=float, default=250.0)
    ap.add_argument("--lambda", dest="lam", type=float, default=0.7)
    ap.add_argument("--lambda-return", type=float, default=None)
    ap.add_argument("--release-at-goal", action="store_true")
    ap.add_argument("--return", dest="return_home", action="store_true")
    ap.add_argument("--land", action="store_true")
    ap.add_argument("--payload-kg", type=float, default=PAYLOAD_KG)
    ap.add_argument("--tolerance", type=float, default=0.03, help="largest |ratio - 1| of time and energy per leg")
    ap.add_argument("--max-s", type=float, default=300.0, help="wall-time bound of the daemon's flight")
    ap.add_argument(
        "--vehicle-clock",
        action="store_true",
        help="judge by the daemon's legs on the test vehicle's clock (its simulation slows on a loaded machine)",
    )
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="rtdpd-compare-") as tmp:
        wall = time.perf_counter()
        daemon, cfg = asyncio.run(fly_daemon(Path(tmp), args))
        daemon_wall = time.perf_counter() - wall
    wall = time.perf_counter()
    sim = fly_sim(cfg, args)
    sim_wall = time.perf_counter() - wall
    rows = ratios(daemon, sim)
    same_legs = len(rows) == len(daemon["legs"]) == len(sim["legs"])
    ok_wall = same_legs and within(rows, ("time_s", "energy_measured_j"), args.tolerance)
    ok_vehicle = same_legs and within(rows, ("time_s_vehicle_clock", "energy_measured_j_vehicle_clock"), args.tolerance)
    ok = ok_vehicle if args.vehicle_clock else ok_wall
    report = {"ok": ok, "ok_wall_clock": ok_wall, "ok_vehicle_clock": ok_vehicle, "tolerance": args.tolerance,
              "legs": rows, "daemon_outcome": daemon["outcome"],
              "sim_outcome": sim["outcome"], "vehicle_pace": daemon["vehicle_pace"],
              "daemon_wall_s": round(daemon_wall, 1), "sim_wall_s": round(sim_wall, 1),
              "daemon": daemon, "sim": sim}  # fmt: skip
    if args.json:
        print(json.dumps(report, indent=1, default=str))
    else:
        print(f"daemon {daemon['outcome']} ({daemon_wall:.0f} s wall)   sim {sim['outcome']} ({sim_wall:.1f} s wall)")
        print(f"{'leg':9} {'figure':32} {'daemon':>10} {'sim':>10} {'sim/daemon':>11}")
        for r in rows:
            for f in (*FIELDS, "time_s_vehicle_clock", "energy_measured_j_vehicle_clock"):
                c = r[f]
                ratio = "-" if c["ratio"] is None else f"{c['ratio']:.4f}"
                print(f"{r['leg']:9} {f:32} {c['daemon']!s:>10} {c['sim']!s:>10} {ratio:>11}")
        print(
            f"test vehicle's pace over the flight: {daemon['vehicle_pace']:.4f} simulated s per wall s (1: real time)"
        )
        paces = ", ".join(f"{r['leg']} {r['vehicle_pace']}" for r in rows)
        print(f"the test vehicle's pace in each leg (simulated s per wall s): {paces}")
        yes = {True: "yes", False: "NO"}
        print(
            f"within {100 * args.tolerance:g} % (time, measured energy, every leg): wall clock {yes[ok_wall]}, "
            f"the vehicle's clock {yes[ok_vehicle]}"
        )
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
