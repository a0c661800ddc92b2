"""Fault rows of the real-time area: CPU-bound processes loading every core of the computer.

Flown by ``tools/fault_matrix.py`` through the daemon benchmark itself (``tools/bench_daemon.py``
in a process of its own, so its hogs and its nice never touch the caller): the test vehicle in a
process of its own, the daemon scheduled as the unit schedules it (``SCHED_RR`` 10, ``Nice=-10``)
where this user may set it (the result names what it got). The suite
covers the row in simulated time instead (the sender thread keeps sending while the loop is
blocked): flying it costs a minute per flight of a loaded machine.
"""

from __future__ import annotations

import asyncio
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

from fault_scenarios import FaultResult, Scenario

BENCH = Path(__file__).resolve().parents[1] / "tools" / "bench_daemon.py"
DISTANCE_M = 250.0
GAP_MAX_MS = 100.0
GAP_P99_MS = 60.0


async def _bench(hogs: int, flights: int) -> dict[str, Any]:
    cmd = [sys.executable, str(BENCH), "--json", "--hogs", str(hogs), "--flights", str(flights),
           "--distance", str(DISTANCE_M)]  # fmt: skip
    proc = await asyncio.to_thread(
        subprocess.run, cmd, capture_output=True, text=True, timeout=200.0 * flights, check=False
    )
    lines = [line for line in proc.stdout.splitlines() if line.startswith("{")]
    if not lines:
        raise RuntimeError(f"the benchmark printed no result (exit {proc.returncode}): {proc.stderr[-500:]}")
    result: dict[str, Any] = json.loads(lines[-1])
    return result


def _why(result: dict[str, Any]) -> str:
    return "; ".join(f["outcome"] for f in result["per_flight"] if f["aborted"]) or "none"


async def cpu_hogs(tmp: Path) -> list[FaultResult]:
    """4 and then 6 CPU-bound processes on the computer while the daemon flies 250 m missions."""
    four = await _bench(4, 1)
    six = await _bench(6, 1)
    gap_max, gap_p99 = four["setpoint_gap_ms_max"], four["setpoint_gap_ms_p99"]
    load = f"load average {four['loadavg_after'][0]:.1f}, CPU steal {four.get('cpu_steal_percent')} %"
    return [
        FaultResult(
            "4 CPU-bound processes on the computer during a mission",
            f"the daemon's set-point gaps stay ≤ {GAP_MAX_MS:g} ms (p99 ≤ {GAP_P99_MS:g} ms); the mission arrives",
            f"gap max {gap_max} ms, p99 {gap_p99} ms, vehicle side max {four['vehicle_gap_ms_max']} ms, "
            f"loop max {four['loop_gap_ms_max']} ms; daemon {four['daemon_sched']}, sender "
            f"{four['per_flight'][0]['sender_priority']}; {load}; "
            f"aborts: {_why(four)}",
            "daemon set-point gap max (ms)",
            gap_max,
            passed=four["aborts"] == 0 and gap_max is not None and gap_max <= GAP_MAX_MS and gap_p99 <= GAP_P99_MS,
            details=four,
        ),
        FaultResult(
            "6 CPU-bound processes on the computer during a mission",
            "no flight aborts",
            f"gap max {six['setpoint_gap_ms_max']} ms, aborts: {_why(six)}; "
            f"load average {six['loadavg_after'][0]:.1f}",
            "aborted flights",
            six["aborts"],
            passed=six["aborts"] == 0,
            details=six,
        ),
    ]


SCENARIOS: dict[str, Scenario] = {"realtime_cpu_hogs": cpu_hogs}

SIMULATED_IN_SUITE: dict[str, str] = {
    "realtime_cpu_hogs": "test_realtime.py::test_sender_keeps_sending_while_the_loop_is_blocked",
}
