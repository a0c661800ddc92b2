"""The flight envelope's rows of the hostile-field table, flown against the test vehicle through
the real MAVSDK: a thrust cap that sinks the vehicle, a 20 m/s head wind, a reported height that
drifts up (the vehicle flies into the ground near B). Each ends the leg with the action that
works (Land here: holding cannot), while PX4 is still in OFFBOARD, with a reason naming the figure.

Figures are simulated seconds (the vehicle's clock) and metres; waits are bounded.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from fault_scenarios import Bench, FaultResult, Scenario
from support import until

from rtdpd import clock
from rtdpd.service.state import State
from rtdpd.sim.vehicle import Mode


def _secs(x: float | None) -> str:
    return "?" if x is None else f"{x:.2f}"


def _height(b: Bench) -> float:
    return -b.vehicle.position_ned[2]


async def _ended_by_envelope(b: Bench, onset_wall: float, timeout_s: float) -> dict[str, Any]:
    """Wait for the daemon to end the leg and PX4 to switch; the figures of how it went."""
    v = b.vehicle
    await until(lambda: b.daemon.state is State.ABORTED, timeout_s, "the envelope to end the leg")
    await until(lambda: v.mode in (Mode.LAND, Mode.HOLD) or not v.armed, 10.0, "PX4's Land or Hold")
    status = (await b.request({"cmd": "status"}))["status"]
    changes = [c for c in v.mode_log if c.wall_s > onset_wall]
    first = changes[0] if changes else None
    return {
        "reason": b.daemon.reason,
        "status_reason": status.get("reason"),
        "mode": first.mode.name if first else v.mode.name,
        "mode_sim_s": first.sim_s if first else None,
        "warned": bool(b.log.named("envelope.fault")),
        "from_offboard": bool(changes) and all(c.mode is not Mode.OFFBOARD for c in changes),
    }


async def thrust_cap(tmp: Path, fraction: float = 0.3) -> FaultResult:
    """The rotors give 30 % of their thrust mid-transport: the vehicle sinks; Land, not Hold."""
    async with Bench(tmp) as b:
        v = b.vehicle
        await b.start((80.0, 0.0), lam=0.5)
        await until(lambda: b.north() > 15.0, 30.0, "15 m flown")
        onset_wall, onset_sim, n0, h0 = clock.now(), v.sim_s, b.north(), _height(b)
        v.faults.max_thrust_fraction = fraction
        end = await _ended_by_envelope(b, onset_wall, 15.0)
        lost = h0 - _height(b)
        detect = None if end["mode_sim_s"] is None else end["mode_sim_s"] - onset_sim
        await until(lambda: v.landed, 30.0, "the vehicle on the ground")
        v.faults.max_thrust_fraction = 1.0
        return FaultResult(
            f"thrust capped at {fraction:.0%} mid-transport: the vehicle sinks",
            "the envelope ends the leg with Land (holding cannot work) from OFFBOARD, the reason names the sink",
            f"{end['reason']}; PX4 {end['mode']} {_secs(detect)} s after the cap, {lost:.1f} m lower, "
            f"{b.north() - n0:.1f} m flown",
            "seconds from the cap to PX4 Land (simulated)",
            None if detect is None else round(detect, 2),
            passed=end["mode"] == "LAND"
            and end["from_offboard"]
            and end["warned"]
            and "sinking" in end["reason"]
            and "envelope" in str(end["status_reason"])
            and detect is not None
            and detect < 4.0,
        )


async def head_wind(tmp: Path, wind_mps: float = 20.0) -> FaultResult:
    """A 20 m/s head wind the planner does not know: the vehicle cannot make headway; Land."""
    async with Bench(tmp, vehicle_kw={"headwind_mps": wind_mps}) as b:
        v = b.vehicle
        await b.start((150.0, 0.0), lam=0.5)
        onset_wall, onset_sim, n0 = clock.now(), v.sim_s, b.north()
        end = await _ended_by_envelope(b, onset_wall, 30.0)
        back = n0 - b.north()
        detect = None if end["mode_sim_s"] is None else end["mode_sim_s"] - onset_sim
        return FaultResult(
            f"{wind_mps:g} m/s head wind (not in the plan)",
            "the envelope ends the leg with Land within seconds; the reason names the wind and the speed",
            f"{end['reason']}; PX4 {end['mode']} {_secs(detect)} s into the transport, blown back {back:.1f} m",
            "seconds from the transport's start to PX4 Land (simulated)",
            None if detect is None else round(detect, 2),
            passed=end["mode"] == "LAND"
            and end["from_offboard"]
            and end["warned"]
            and "wind" in end["reason"]
            and detect is not None
            and detect < 10.0,
        )


async def height_drift(tmp: Path, drift_mps: float = 0.4) -> FaultResult:
    """The reported height drifts up 0.4 m/s: the mission descends into the ground near B. The
    drift itself is the telemetry windows' to see (row ``telemetry_altitude_drift``: Hold within
    4 s); here they are blinded to it, so the envelope is the backstop that ends the leg on the
    ground."""
    blind = {"telemetry": {"height_tolerance_m": 100.0, "height_growth_mps": 10.0}}
    async with Bench(tmp, overrides=blind) as b:
        v = b.vehicle
        real = v._telemetry_position
        start: dict[str, float] = {}

        def drifting() -> tuple[float, float, float] | None:
            pos = real()
            if pos is None or "t" not in start:
                return pos
            return (pos[0], pos[1], pos[2] - drift_mps * (v.sim_s - start["t"]))

        v._telemetry_position = drifting  # type: ignore[method-assign]
        await b.start((100.0, 0.0), lam=0.7)
        onset_wall = clock.now()
        start["t"] = v.sim_s
        end = await _ended_by_envelope(b, onset_wall, 40.0)
        v._telemetry_position = real  # type: ignore[method-assign]
        detect = None if end["mode_sim_s"] is None else end["mode_sim_s"] - start["t"]
        return FaultResult(
            f"reported height drifts up {drift_mps:g} m/s, unseen by the telemetry windows (into the ground)",
            "the leg ends on the ground contact (Land), not 80 s in 'final horizon'",
            f"{end['reason']}; PX4 {end['mode']} {_secs(detect)} s after the drift began, "
            f"{math.hypot(100.0 - b.north(), b.vehicle.position_ned[1]):.1f} m from B",
            "seconds from the drift's start to PX4's action (simulated)",
            None if detect is None else round(detect, 2),
            passed=end["mode"] in ("LAND", "HOLD") and end["warned"] and "envelope" in end["reason"]
            and detect is not None and detect < 30.0,
        )  # fmt: skip


SCENARIOS: dict[str, Scenario] = {
    "envelope_sink": thrust_cap,
    "envelope_headwind": head_wind,
    "envelope_height_drift": height_drift,
}

SIMULATED_IN_SUITE: dict[str, str] = {
    "envelope_headwind": "test_envelope.py::test_sim_head_wind_beyond_reach_lands",
    "envelope_height_drift": "test_envelope.py::test_sim_flown_into_the_ground_lands",
}
