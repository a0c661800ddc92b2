#!/usr/bin/env python3
"""The safety core's fault matrix: every fault of the hostile-field table flown against the
test vehicle, printed as expected / happened / figure / verdict.

The scenarios are the ones tests/test_faults.py asserts on (tests/fault_registry.py: the safety
core's in tests/fault_scenarios.py, each field area's in tests/faults_<area>.py). Each row flies
in simulated time through the virtual link where it can (rtdpd.sim.virtual_link; the same
scenario code), and through the real MAVSDK in real time where it cannot (another process, the
control socket, the watchdog thread: fault_registry.REALTIME_ONLY); ``--realtime`` flies every
row the old way, through the real MAVSDK.

    tools/fault_matrix.py [--json] [--only telemetry,sigkill] [--distance 250] [--realtime]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import fault_registry  # lives beside the tests that share it
import fault_scenarios

from rtdpd.sim.virtual_time import run_virtual


async def _row(
    name: str, tmp: Path, distance_m: float
) -> fault_scenarios.FaultResult | list[fault_scenarios.FaultResult]:
    if name == "packet_loss":
        return await fault_scenarios.packet_loss(tmp, distance_m)
    return await fault_registry.SCENARIOS[name](tmp)


def _run(names: list[str], distance_m: float, realtime: bool) -> list[fault_scenarios.FaultResult]:
    results: list[fault_scenarios.FaultResult] = []
    for name in names:
        with tempfile.TemporaryDirectory(prefix=f"rtdpd-fault-{name}-") as tmp:
            try:
                if realtime or name in fault_registry.REALTIME_ONLY:
                    out = asyncio.run(_row(name, Path(tmp), distance_m))
                else:
                    out = run_virtual(_row(name, Path(tmp), distance_m), start_s=1000.0)
            except Exception as exc:  # a scenario that cannot even finish is a failed row, not a crash
                out = fault_scenarios.FaultResult(name, "the scenario completes", f"error: {exc}", "-", None, False)
        results.extend(out if isinstance(out, list) else [out])
    return results


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="one JSON object per fault")
    ap.add_argument("--only", help=f"comma-separated scenarios: {', '.join(fault_registry.SCENARIOS)}")
    ap.add_argument("--distance", type=float, default=250.0, help="length of the packet-loss mission (m)")
    ap.add_argument(
        "--realtime",
        action="store_true",
        help="fly every row through the real MAVSDK in real time (default: simulated time where it can)",
    )
    args = ap.parse_args()
    names = [n.strip() for n in args.only.split(",")] if args.only else list(fault_registry.SCENARIOS)
    unknown = [n for n in names if n not in fault_registry.SCENARIOS]
    if unknown:
        ap.error(f"unknown scenario(s): {', '.join(unknown)}")
    for r in (results := _run(names, args.distance, args.realtime)):
        if args.json:
            print(json.dumps(r.as_dict(), default=str), flush=True)
        else:
            print(f"{'PASS' if r.passed else 'FAIL'}  {r.fault}")
            print(f"      expected: {r.expected}")
            print(f"      happened: {r.happened}")
            print(f"      {r.figure}: {r.value}", flush=True)
    failed = [r for r in results if not r.passed]
    if not args.json:
        print(f"\n{len(results) - len(failed)}/{len(results)} faults pass")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
