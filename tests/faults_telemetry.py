"""Fault rows of telemetry consistency (issue 16, items 2 and 3), flown against the test vehicle.

The estimate's faults are the test vehicle's (rtdpd/sim/vehicle/estimator.py): PX4 flies its own
estimate, so a drifting reported position moves the real vehicle. The walk, staircase, altitude
drift and stalled-companion rows fly ``rtdpd serve`` in a process of its own (``pythonpath``
may point it at another checkout, to reproduce a row against older code); the suite covers
them in simulated time (``SIMULATED_IN_SUITE``) and flies only the short reset row.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import os
import signal
import subprocess
import sys
from collections.abc import AsyncIterator, Callable
from pathlib import Path
from typing import Any

from fault_scenarios import (
    TAKEOFF_M,
    Bench,
    FaultResult,
    Scenario,
    _status,
    _wait_idle,
    bench_config,
    new_vehicle,
    write_config,
)
from support import free_udp_port, until

from rtdpd import clock
from rtdpd.service.state import State
from rtdpd.sim.vehicle import Mode, TestVehicle
from rtdpd.sim.vehicle.estimator import HEALTHY_FLAGS

_OTHER_CHECKOUT = (
    "import sys; root = sys.argv.pop(1); sys.meta_path[:] = [f for f in sys.meta_path if 'editable' not in "
    "repr(f).lower()]; sys.path.insert(0, root); from rtdpd.cli import main; sys.argv[0] = 'rtdpd'; "
    "sys.exit(main())"
)


@contextlib.asynccontextmanager
async def _serve(config_file: Path, pythonpath: str | None) -> AsyncIterator[subprocess.Popen[bytes]]:
    cmd = [sys.executable, "-m", "rtdpd"]
    if pythonpath:  # an editable install's finder comes before PYTHONPATH: put the other checkout first
        cmd = [sys.executable, "-c", _OTHER_CHECKOUT, pythonpath]
    err = open(config_file.parent / "serve.log", "wb")  # noqa: SIM115 - the child owns it
    proc = subprocess.Popen([*cmd, "serve", "--config", str(config_file)], stdout=subprocess.DEVNULL, stderr=err)
    err.close()
    proc.err_path = Path(err.name)  # type: ignore[attr-defined]
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(10)


async def _flight(tmp: Path, goal_m: float, onset_m: float, inject: Callable[[TestVehicle, int], Any],
                  pythonpath: str | None = None) -> dict[str, Any]:  # fmt: skip
    """Fly A → (goal_m, 0) at λ 0.5 from a 5 m take-off, call ``inject(vehicle, serve pid)`` once
    ``onset_m`` is flown, and wait for PX4 to leave OFFBOARD (the daemon's Hold, or its hand-back
    at B). Figures from the vehicle's true state at that moment."""
    port = free_udp_port()
    cfg = bench_config(tmp, port)
    config_file = write_config(tmp, cfg)
    with new_vehicle(cfg, port) as v:
        async with _serve(config_file, pythonpath) as proc:
            sock = cfg.service.socket_path
            await _wait_idle(sock, proc, 60.0)
            start = {"cmd": "mission.start", "lambda": 0.5, "goal": [goal_m, 0], "takeoff": True}
            from rtdpd.service import control

            reply = await asyncio.to_thread(control.request, sock, start)
            assert reply.get("ok"), reply
            await until(lambda: v.mode is Mode.OFFBOARD and v.position_ned[0] > onset_m, 90.0, "the onset")
            onset_sim, onset_wall = v.sim_s, clock.now()
            task = inject(v, proc.pid)
            await until(lambda: v.mode is not Mode.OFFBOARD, 60.0 + goal_m / 2.0, "PX4 to leave OFFBOARD")
            left_sim = next((c.sim_s for c in v.mode_log if c.wall_s > onset_wall), v.sim_s)
            n, e, d = v.position_ned
            if isinstance(task, asyncio.Task):
                task.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await task
            status = None
            for _ in range(300):  # the hand-back at B ends within mission.handback_settle_max_s
                status = await _status(sock)
                if status is not None and status.get("state") in (State.IDLE.value, State.ABORTED.value,
                                                                    State.HANDED_OVER.value):  # fmt: skip
                    break
                await asyncio.sleep(0.1)
            v.faults.position_drift_mps = (0.0, 0.0, 0.0)
            v.faults.position_step_every_s = 0.0
            log = proc.err_path.read_text(errors="replace")  # type: ignore[attr-defined]
    status = status or {}
    last = status.get("last_flight") or {}
    return {
        "seconds_to_leave_offboard_sim": round(left_sim - onset_sim, 2),
        "mode_after": v.mode.name,
        "off_track_m": round(e, 2),
        "height_error_m": round(-d - TAKEOFF_M, 2),
        "short_of_b_m": round(goal_m - n, 2),
        "state": status.get("state"),
        "reason": status.get("reason", ""),
        "outcome": last.get("outcome"),
        "arrived": last.get("arrived"),
        "false_jumps": log.count("jumped"),
        "inconsistent": "inconsistent" in str(status.get("reason", "")),
    }


def _drift(rate: tuple[float, float, float]) -> Callable[[TestVehicle, int], None]:
    def inject(v: TestVehicle, _pid: int) -> None:
        v.faults.position_drift_mps = rate

    return inject


async def walk(tmp: Path, pythonpath: str | None = None) -> FaultResult:
    f = await _flight(tmp, 250.0, 20.0, _drift((0.0, 0.5, 0.0)), pythonpath)
    return FaultResult(
        "reported position walks 0.5 m/s sideways, the velocity disagrees (250 m leg)",
        "the window check flags it before B (after ~14 s: PX4 SIH's own EKF2 disagrees by 4.9 m over 10 s); Hold",
        f"{f['reason']}; PX4 {f['mode_after']} {f['seconds_to_leave_offboard_sim']} s after the onset",
        "true distance off the track when PX4 left OFFBOARD (m)",
        f["off_track_m"],
        passed=f["inconsistent"] and f["mode_after"] == "HOLD" and abs(f["off_track_m"]) < 9.0
        and f["short_of_b_m"] > 5.0,
        details=f,
    )


async def staircase(tmp: Path, pythonpath: str | None = None) -> FaultResult:
    def inject(v: TestVehicle, _pid: int) -> None:
        v.faults.position_step_m, v.faults.position_step_every_s = (1.5, 0.0, 0.0), 1.0

    f = await _flight(tmp, 150.0, 20.0, inject, pythonpath)
    return FaultResult(
        "a +1.5 m step of the reported position every second (each under the 2 m jump tolerance)",
        "flagged within ~2 steps; Hold well short of B, never 'arrived'",
        f"{f['reason']}; PX4 {f['mode_after']} {f['seconds_to_leave_offboard_sim']} s after the first step",
        "seconds from the first step to Hold (simulated)",
        f["seconds_to_leave_offboard_sim"],
        passed=f["inconsistent"] and f["mode_after"] == "HOLD" and f["seconds_to_leave_offboard_sim"] < 3.0,
        details=f,
    )


async def altitude_drift(tmp: Path, pythonpath: str | None = None) -> list[FaultResult]:
    out = []
    for rate, what in ((0.5, "down 0.5 m/s"), (-0.4, "up 0.4 m/s")):
        sub = tmp / what.split()[0]
        sub.mkdir(exist_ok=True)
        f = await _flight(sub, 150.0, 20.0, _drift((0.0, 0.0, rate)), pythonpath)
        out.append(FaultResult(
            f"reported altitude drifts {what}",
            "flagged within ~4 s, the true height within 2 m of the commanded; Hold",
            f"{f['reason']}; PX4 {f['mode_after']} {f['seconds_to_leave_offboard_sim']} s after the onset",
            "true height error when PX4 left OFFBOARD (m)",
            f["height_error_m"],
            passed=f["inconsistent"] and f["mode_after"] == "HOLD" and abs(f["height_error_m"]) < 2.0,
            details=f,
        ))  # fmt: skip
    return out


#: How long the stalled companion stops: below service.watchdog_s (0.5 s), whose Hold is right for
#: a longer stall of the whole process; the mission worker alone stalls longer under load.
STALL_S = 0.4


async def stalled_companion(tmp: Path, pythonpath: str | None = None) -> FaultResult:
    """The daemon's whole process stopped for 0.4 s every 2 s (SIGSTOP/SIGCONT), as CPU-bound
    processes on 2 cores starve it: telemetry queues in the socket and arrives in a burst."""
    stalls = [0]

    def inject(_v: TestVehicle, pid: int) -> asyncio.Task[None]:
        async def stall() -> None:
            while True:
                os.kill(pid, signal.SIGSTOP)
                try:
                    await asyncio.sleep(STALL_S)
                finally:
                    os.kill(pid, signal.SIGCONT)
                stalls[0] += 1
                await asyncio.sleep(2.0 - STALL_S)

        return asyncio.create_task(stall())

    f = await _flight(tmp, 150.0, 15.0, inject, pythonpath)
    f["stalls"] = stalls[0]
    return FaultResult(
        f"the companion stalls {STALL_S:g} s every 2 s (queued telemetry arrives in bursts)",
        "no false 'position jumped': the mission arrives at B",
        f"{f['outcome']}; {f['stalls']} stalls; {f['false_jumps']} 'jumped' in the journal",
        "'position jumped' rejections in the journal",
        f["false_jumps"],
        passed=f["arrived"] is True and f["false_jumps"] == 0 and stalls[0] >= 3,
        details=f,
    )


async def announced_reset(tmp: Path) -> FaultResult:
    """EKF2 resets its position 3 m sideways mid-leg and announces it (ODOMETRY's counter): no
    fault; PX4 and the mission fly on in the new estimate and end at B in it. Also checked: the
    samples carry PX4's stamps, reset counter and estimator flags."""
    async with Bench(tmp) as b:
        v = b.vehicle
        s0 = b.daemon.link.sample
        stamped = s0 is not None and s0.autopilot_t_s is not None and s0.reset_counter == 0
        flags_ok = s0 is not None and s0.estimator_flags in (None, HEALTHY_FLAGS)
        await b.start((60.0, 0.0), lam=0.5)
        await until(lambda: b.north() > 25.0, 40.0, "25 m flown")
        v.estimator.reset((0.0, 3.0, 0.0))
        await until(lambda: not b.daemon.sm.active, 60.0, "the mission to end")
        summary = b.daemon.last_summary or {}
        n, e, _ = v.estimator.reported(v.position_ned)  # where PX4 (and so the mission) believes it is
        miss = math.hypot(n - 60.0, e)
        faults = b.log.named("telemetry.fault")
        rejections = sum(f.get("count", 1) for f in b.log.named("telemetry.rejected")[:1])
    return FaultResult(
        "EKF2 resets its position by 3 m mid-leg and announces it (ODOMETRY reset_counter)",
        "not a fault: the new position is the reference; arrives at B (in PX4's estimate); samples stamped by PX4",
        f"{summary.get('outcome')}; {len(faults)} telemetry faults; stamped {stamped}; {rejections} samples rejected",
        "distance from B at the end, in PX4's estimate (m)",
        round(miss, 2),
        passed=summary.get("arrived") is True and not faults and miss < 0.5 and stamped and flags_ok,
        details={"telemetry_rejected": summary.get("telemetry_rejected")},
    )


SCENARIOS: dict[str, Scenario] = {
    "telemetry_walk": walk,
    "telemetry_staircase": staircase,
    "telemetry_altitude_drift": altitude_drift,
    "telemetry_stalled_companion": stalled_companion,
    "telemetry_announced_reset": announced_reset,
}

#: rows that fly a separate `rtdpd serve` process against a UDP test vehicle: real time only
REALTIME_ONLY = frozenset(
    {"telemetry_walk", "telemetry_staircase", "telemetry_altitude_drift", "telemetry_stalled_companion"}
)

_WINDOWS = "test_telemetry_windows.py::"
SIMULATED_IN_SUITE: dict[str, str] = {
    "telemetry_walk": _WINDOWS + "test_a_sideways_walk_whose_velocity_disagrees_is_flagged",
    "telemetry_staircase": _WINDOWS + "test_a_staircase_of_sub_tolerance_steps_is_flagged",
    "telemetry_altitude_drift": _WINDOWS + "test_altitude_drifting_down_or_up_is_flagged_within_seconds",
    "telemetry_stalled_companion": _WINDOWS + "test_queued_samples_delivered_late_in_a_burst_are_no_jump",
}
