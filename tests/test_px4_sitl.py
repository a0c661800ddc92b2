"""Opt-in: flights against a real PX4 SITL, with tolerances taken from what PX4 really does.

Run with a PX4 v1.15 SITL (SIH quadrotor, airframe 10040, COM_OBL_RC_ACT = 4) up and
``RTDPD_PX4_URL=udpin://0.0.0.0:14540 pytest -m px4_sitl tests/test_px4_sitl.py``. Skipped when
the variable is not set (CI has no PX4). The tests fly one after the other on the same SITL
(about 6 minutes, the first one waiting up to 90 s for a fresh SIH to become armable) and every
one brings the vehicle down in a ``finally``, whatever failed.

Where a bound comes from, the comment beside it says: "recording" is
/work/shared/data/px4_sitl/px4_v1.15.4_sih_velocity_steps.csv (see the README beside it), "SITL
runs" are the flights of these tests on a PX4 release/1.15 SIH build (v1.15.2 era).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
from mavsdk.asyncio.plugins.offboard import OffboardError
from mavsdk.asyncio.plugins.telemetry import FlightMode
from px4_sitl_flows import (
    Drone,
    Row,
    arm_and_takeoff,
    arrival_from_log,
    brought_down,
    call,
    connect,
    ensure_param_int,
    fly_to_and_hold,
    fly_velocity,
    land_if_airborne,
    mode_is,
    poll,
    start_offboard,
    wait_healthy,
    watch,
)

from rtdpd.io.flightlog import read_flight_log

PX4_URL = os.environ.get("RTDPD_PX4_URL")
pytestmark = [
    pytest.mark.px4_sitl,
    pytest.mark.skipif(not PX4_URL, reason="set RTDPD_PX4_URL to a running PX4 SITL, e.g. udpin://0.0.0.0:14540"),
]

ALTITUDE_M = 10.0
#: A fresh SIH needs ~35-40 s until armable (notes); a warm one answers at once.
HEALTH_S = 90.0
#: PX4's offboard-loss action must end an unattended flight: 4 = Land, as in the recording.
OBL_LAND = 4


def report(**figures: float | str | None) -> None:
    """Print what PX4 did (``pytest -s`` shows it), one ``px4_sitl:`` line per test."""
    text = " ".join(f"{k}={v:.3f}" if isinstance(v, float) else f"{k}={v}" for k, v in figures.items())
    print(f"\npx4_sitl: {text}", flush=True)


async def ready(drone: Drone) -> None:
    """PX4, healthy, on the ground and disarmed, with the offboard-loss action of the recording."""
    assert (await call(drone.system.autopilot_type(), "autopilot type")).name == "PX4"
    await land_if_airborne(drone)  # a previous run that could not finish its landing
    if await drone.mode() is FlightMode.OFFBOARD:
        # A flight that left OFFBOARD for Land leaves PX4 v1.15 back in OFFBOARD once it disarms
        # (UserModeIntention::onDisarm: the last mode that does not prevent arming), and there it
        # refuses to arm without a set-point stream (not armable, "offboard control signal lost").
        # Hold, as a pilot would select on the ground.
        await call(drone.action.hold(), "Hold on the ground")
        await poll(lambda: mode_is(drone, FlightMode.HOLD), 5.0, "Hold on the ground")
    await wait_healthy(drone, HEALTH_S)
    await ensure_param_int(drone, "COM_OBL_RC_ACT", OBL_LAND)


# --------------------------------------------------------------------------- PX4's velocity loop

#: The velocity-step answer of PX4 v1.15 SIH (airframe 10040, default gains), measured on a
#: 0 -> 5 m/s step north held for 8 s and a step back to 0 held for 6 s.
#: - 63 % of the step: recording 1.12 / 1.23 / 1.30 s (steps to 2, 5, 8 m/s), 0.73-0.95 s for
#:   steps down; SITL runs 0 -> 5 m/s: see the README of the recording and the report line.
T63_S = (0.8, 1.8)
#: - after 8 s at 5 m/s PX4 is still short of it (drag, slow integrator): recording 4.62 m/s
#:   (0.92 of the set-point, from 1.76 m/s); SITL runs from rest: see the report line.
#:   Never above the set-point by more than noise.
V_END_FRACTION = (0.85, 1.02)
#: - 6 s after the step back to 0 the vehicle still moves: recording 0.19 m/s after -2.5 m/s
#:   (6 s) and 0.62 m/s after 7.5 m/s (8 s). Bound: at most 0.15 of the step.
RESIDUAL_FRACTION = 0.15


def t63(rows: list[Row], t_step: float, v0: float, v1: float) -> float | None:
    for r in rows:
        if r.t_s >= t_step and (r.vn - v0) / (v1 - v0) >= 0.632:
            return r.t_s - t_step
    return None


async def test_px4_sitl_velocity_step_answer() -> None:
    assert PX4_URL is not None
    async with connect(PX4_URL) as drone:
        await ready(drone)
        with pytest.raises(OffboardError):
            await call(drone.offboard.start(), "offboard start without a set-point")  # MAVSDK's own check
        async with brought_down(drone):
            await arm_and_takeoff(drone, ALTITUDE_M)
            await start_offboard(drone)
            rows = await fly_velocity(drone, [(0.0, 3.0), (5.0, 8.0), (0.0, 6.0)])
            assert await mode_is(drone, FlightMode.OFFBOARD)
    up = t63(rows, 3.0, 0.0, 5.0)
    v_end = [r.vn for r in rows if 3.0 <= r.t_s < 11.0][-1]
    down = t63(rows, 11.0, v_end, 0.0)
    residual = abs(rows[-1].vn)
    report(t63_up_s=up, v_after_8s_mps=v_end, t63_down_s=down, residual_after_6s_mps=residual)
    assert up is not None and T63_S[0] <= up <= T63_S[1], f"63 % of 0 -> 5 m/s after {up} s"
    assert V_END_FRACTION[0] * 5.0 <= v_end <= V_END_FRACTION[1] * 5.0, f"{v_end:.2f} m/s after 8 s at 5 m/s"
    assert down is not None and down <= T63_S[1], f"63 % of the step back to 0 after {down} s"
    assert residual <= RESIDUAL_FRACTION * v_end, f"still {residual:.2f} m/s 6 s after the step back to 0"


# --------------------------------------------------------------------------- holding a point

#: Our own position hold through velocity set-points (0.5/s, as the old test) after a 20 m
#: flight at up to 3 m/s, from the moment it is first within 0.15 m and 0.15 m/s: the largest
#: horizontal distance from the point during the next 3 s. PX4's velocity integrator, wound up
#: against drag on the way, unwinds slowly and pushes the vehicle off again: 0.333 m measured
#: when this bound was 0.3 m (the failure that opened issue 9 item 6); a 0 set-point leaves
#: 0.2-0.25 m/s for seconds and the position+velocity trajectory creeps back at 0.2-0.45 m/s
#: (recording). SITL runs: see the report line.
OWN_HOLD_M = 0.6
#: PX4's own Hold (AUTO_LOITER) entered by offboard.stop(): the largest horizontal distance,
#: over 8 s, from where the vehicle was when PX4 reported HOLD. It brakes from the residual
#: speed and holds the braking point: SITL runs, see the report line.
PX4_HOLD_M = 1.0
#: ... and after those 8 s it is slow again (recording: 0.2-0.45 m/s creeping, position held).
PX4_HOLD_SPEED_MPS = 0.3


async def test_px4_sitl_offboard_hold_then_px4_hold_then_land() -> None:
    assert PX4_URL is not None
    async with connect(PX4_URL) as drone:
        await ready(drone)
        async with brought_down(drone):
            await arm_and_takeoff(drone, ALTITUDE_M)
            await start_offboard(drone)
            settle_s, held = await fly_to_and_hold(drone, 20.0)
            await call(drone.offboard.stop(), "offboard stop")
            await poll(lambda: mode_is(drone, FlightMode.HOLD), 5.0, "Hold after offboard.stop()")
            hold = await watch(drone, 8.0)
            # Land explicitly (brought_down would too): this is the flow under test.
            await call(drone.action.land(), "land")
            await poll(lambda: mode_is(drone, FlightMode.LAND), 5.0, "LAND after action.land()")
            await poll(lambda: _landed_disarmed(drone), 90.0, "landed and disarmed", 0.5)
    own = max(math.hypot(n, e) for _, n, e, _ in held)
    p0 = hold[0]
    px4 = max(math.hypot(r.north_m - p0.north_m, r.east_m - p0.east_m) for r in hold)
    px4_speed = math.hypot(hold[-1].vn, hold[-1].ve)
    report(settle_s=settle_s, own_hold_max_m=own, px4_hold_max_m=px4, px4_hold_speed_end_mps=px4_speed)
    assert own <= OWN_HOLD_M, f"own hold strayed {own:.3f} m"
    assert px4 <= PX4_HOLD_M, f"PX4 Hold strayed {px4:.3f} m"
    assert px4_speed <= PX4_HOLD_SPEED_MPS, f"PX4 Hold still at {px4_speed:.2f} m/s after 8 s"


async def _landed_disarmed(drone: Drone) -> bool:
    return not await drone.in_air() and not await drone.armed()


# --------------------------------------------------------------------------- a whole mission

#: Item 4 of issue 9: the transport passes B by at most 0.5 m and is within 0.3 m and 0.2 m/s of
#: B at most 3 s after first coming within 0.3 m. (Recording, before: 2.97 m past B, 23.0 s.)
MAX_OVERSHOOT_M = 0.5
MAX_SETTLE_S = 3.0
ARRIVAL_M = 0.3
ARRIVAL_MPS = 0.2
GOAL = (150.0, 0.0)
LAMBDA = 0.7
#: serve: MAVSDK's connect (link.connect_timeout_s 30 s) + health (link.health_timeout_s 90 s)
#: + the planner's tables.
SERVE_READY_S = 150.0
#: take-off to 10 m (~15 s) + 150 m at λ = 0.7 (~20 s on PX4, recording) + the approach (23 s in
#: the recording, before item 4) + Land's acknowledgement: a mission still flying after 180 s is
#: a failure, not a slow pass.
MISSION_S = 180.0


def _rtdpd(*args: str) -> list[str]:
    return [sys.executable, "-m", "rtdpd", *args]


def _tail(path: Path, lines: int = 30) -> str:
    with contextlib.suppress(OSError):
        return "\n".join(path.read_text(errors="replace").splitlines()[-lines:])
    return ""


def _stop(proc: subprocess.Popen[bytes], timeout_s: float = 10.0) -> int | None:
    """SIGTERM (the daemon ends within ~2 s, commanding Hold if PX4 is in OFFBOARD), then SIGKILL."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5.0)
    return proc.returncode


async def test_px4_sitl_whole_mission_through_the_cli(tmp_path: Path) -> None:
    """``rtdpd serve`` against the SITL, ``rtdpd mission start --takeoff --land`` through the CLI,
    and arrival at B judged from the flight log the daemon wrote."""
    assert PX4_URL is not None
    async with connect(PX4_URL) as drone:  # then closed: the daemon needs the port
        await ready(drone)
    run_dir = Path(tempfile.mkdtemp(prefix="rtdpd-sitl-"))  # short: AF_UNIX paths end at 108 bytes
    log_dir = tmp_path / "flights"
    cfg = tmp_path / "rtdpd.yaml"
    cfg.write_text(
        json.dumps(  # JSON is YAML
            {
                "link": {"url": PX4_URL},
                "service": {"socket_path": str(run_dir / "rtdpd.sock"), "log_dir": str(log_dir)},
            }
        )
    )
    serve_log = tmp_path / "serve.log"
    with open(serve_log, "wb") as out:
        daemon = subprocess.Popen(
            _rtdpd("serve", "--config", str(cfg), "--json-logs"), stdout=out, stderr=subprocess.STDOUT
        )
    try:
        deadline = time.monotonic() + SERVE_READY_S
        while "service.ready" not in serve_log.read_text(errors="replace"):
            assert daemon.poll() is None, f"rtdpd serve exited {daemon.returncode}:\n{_tail(serve_log)}"
            assert time.monotonic() < deadline, f"rtdpd serve not ready in {SERVE_READY_S:g} s:\n{_tail(serve_log)}"
            await asyncio.sleep(0.5)
        start = await asyncio.to_thread(
            subprocess.run,
            _rtdpd(
                "mission",
                "--config",
                str(cfg),
                "start",
                "--lambda",
                str(LAMBDA),
                "--goal",
                f"{GOAL[0]:g},{GOAL[1]:g}",
                "--takeoff",
                "--land",
            ),
            capture_output=True,
            text=True,
            timeout=30.0,
        )
        assert start.returncode == 0, f"mission start: {start.stdout}{start.stderr}\n{_tail(serve_log)}"
        assert "mission started" in start.stdout
        deadline = time.monotonic() + MISSION_S
        while not (summaries := sorted(log_dir.glob("flight-*.json"))):
            assert daemon.poll() is None, f"rtdpd serve exited {daemon.returncode}:\n{_tail(serve_log)}"
            assert time.monotonic() < deadline, f"no mission summary after {MISSION_S:g} s:\n{_tail(serve_log)}"
            await asyncio.sleep(0.5)
        summary = json.loads(summaries[0].read_text())
        flight = read_flight_log(summaries[0].with_suffix(".csv"))
    finally:
        code = await asyncio.to_thread(_stop, daemon)
        async with connect(PX4_URL) as drone:
            landed_by_test = await land_if_airborne(drone)
    a = arrival_from_log(flight, GOAL, ARRIVAL_M, ARRIVAL_MPS)
    report(
        outcome=summary.get("outcome"),
        time_s=summary.get("time_s"),
        transport_s=a.transport_s,
        overshoot_m=a.overshoot_m,
        first_near_s=a.first_near_s,
        first_near_2d_s=a.first_near_2d_s,
        arrival_s=a.arrival_s,
        settle_s=a.settle_s,
        max_speed_mps=a.max_speed_mps,
        max_cross_track_m=a.max_cross_track_m,
        energy_j=summary.get("energy_j"),
        serve_exit=code,
        landed_by_test=str(landed_by_test),
    )
    assert summary.get("outcome") == "arrived", f"summary: {summary}"
    assert code == 0, f"rtdpd serve exited {code} on SIGTERM:\n{_tail(serve_log)}"
    assert a.arrival_s is not None, "the flight log never shows the vehicle within 0.3 m and 0.2 m/s of B"
    assert a.overshoot_m <= MAX_OVERSHOOT_M, f"passed B by {a.overshoot_m:.2f} m"
    assert a.settle_s is not None and a.settle_s <= MAX_SETTLE_S, (
        f"{a.settle_s:.1f} s from first within {ARRIVAL_M} m of B to within {ARRIVAL_M} m and {ARRIVAL_MPS} m/s"
    )
