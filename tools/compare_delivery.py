#!/usr/bin/env python3
"""The same delivery flown twice: by the daemon on the test vehicle (the real MAVSDK over
loopback, the serial EPM on a pty dropping the payload from the vehicle at B; real time) and by
``rtdpd.sim.delivery.simulate_delivery`` (simulated time); prints each leg's time and energy
side by side and their ratios (simulated / daemon), or all of it as JSON with ``--json``.

The issue's check: ``--distance 250 --lambda 0.7 --release-at-goal --return``, each leg's time and
energy within 3 % (``--tolerance``); the exit status is 1 when a ratio is outside it.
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
            reply = await b.request(req)
            if not reply.get("ok"):
                raise SystemExit(f"the daemon refused the mission: {reply}")
            deadline = time.monotonic() + args.max_s
            await asyncio.sleep(1.0)
            while b.daemon.sm.active or b.daemon.last_summary is None:
                if time.monotonic() > deadline:
                    raise SystemExit(f"the daemon's delivery did not end within {args.max_s:g} s")
                await asyncio.sleep(0.1)
            summary = b.daemon.last_summary
    assert summary is not None
    return summary, b.cfg


def fly_sim(cfg: Any, args: argparse.Namespace) -> dict[str, Any]:
    from rtdpd.sim.delivery import simulate_delivery

    result = simulate_delivery(
        cfg, distance_m=args.distance, lam=args.lam, release_at_goal=args.release_at_goal, return_home=args.return_home,
        land=args.land, lambda_return=args.lambda_return, takeoff_altitude_m=cfg.service.takeoff_altitude_m,
    )  # fmt: skip
    return result.to_json()


def ratios(daemon: dict[str, Any], sim: dict[str, Any]) -> list[dict[str, Any]]:
    rows = []
    for d_leg, s_leg in zip(daemon["legs"], sim["legs"], strict=False):
        row: dict[str, Any] = {"leg": d_leg["leg"]}
        for f in FIELDS:
            d, s = d_leg.get(f), s_leg.get(f)
            row[f] = {"daemon": d, "sim": s, "ratio": round(s / d, 4) if d and s is not None else None}
        rows.append(row)
    return rows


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
    checked = [r[f]["ratio"] for r in rows for f in ("time_s", "energy_measured_j")]
    ok = len(rows) == len(daemon["legs"]) == len(sim["legs"]) and all(
        x is not None and abs(x - 1.0) <= args.tolerance for x in checked)  # fmt: skip
    report = {"ok": ok, "tolerance": args.tolerance, "legs": rows, "daemon_outcome": daemon["outcome"],
              "sim_outcome": sim["outcome"], "daemon_wall_s": round(daemon_wall, 1), "sim_wall_s": round(sim_wall, 1),
              "daemon": daemon, "sim": sim}  # fmt: skip
    if args.json:
        print(json.dumps(report, indent=1, default=str))
    else:
        print(f"daemon {daemon['outcome']} ({daemon_wall:.0f} s wall)   sim {sim['outcome']} ({sim_wall:.1f} s wall)")
        print(f"{'leg':9} {'figure':20} {'daemon':>10} {'sim':>10} {'sim/daemon':>11}")
        for r in rows:
            for f in FIELDS:
                c = r[f]
                ratio = "-" if c["ratio"] is None else f"{c['ratio']:.4f}"
                print(f"{r['leg']:9} {f:20} {c['daemon']!s:>10} {c['sim']!s:>10} {ratio:>11}")
        print(f"within {100 * args.tolerance:g} % (time, measured energy, every leg): {'yes' if ok else 'NO'}")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
