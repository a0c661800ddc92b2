"""Will the battery suffice? The test vehicle refuses, then drains, through the real MAVSDK."""

from __future__ import annotations

import re
from pathlib import Path

from fault_scenarios import Bench, until

from rtdpd.service.daemon import State
from rtdpd.sim.vehicle import Mode, TestVehicle

NUMBERS = re.compile(r"needs (\d+\.\d) Wh .* the battery has (\d+\.\d) Wh above the 20 % reserve")


async def test_a_mission_the_battery_cannot_fly_is_refused_with_both_numbers(tmp_path: Path) -> None:
    # A 300 mAh 4S pack (4.4 Wh): 80 m with take-off, hover at B and landing needs more than its 80 %.
    small = {"battery": {"capacity_wh": 4.4}, "vehicle": {"battery_capacity_mah": 300.0}}
    async with Bench(tmp_path, overrides=small) as b:
        reply = await b.request({"cmd": "mission.start", "lambda": 0.5, "goal": [80, 0], "takeoff": True})
        assert reply["ok"] is False, reply
        got = NUMBERS.search(reply["error"])
        assert got is not None, reply["error"]
        needed, available = float(got.group(1)), float(got.group(2))
        assert needed > available == 3.5  # 80 % of 4.4 Wh, the vehicle full
        assert "battery.reserve_pct" in reply["error"] and "battery.capacity_wh" in reply["error"]
        assert b.daemon.state is State.IDLE and not b.vehicle.armed
        checked = b.log.named("battery.check")[-1]
        assert checked["suffices"] is False and round(checked["needed_wh"], 1) == needed


def _half_charged(v: TestVehicle) -> None:
    v._battery.soc = 0.45  # accepted: 25 % of 74 Wh above the reserve, a few Wh needed


async def test_a_battery_drained_in_flight_ends_the_transport_with_a_landing(tmp_path: Path) -> None:
    async with Bench(tmp_path, vehicle_setup=_half_charged) as b:
        await b.start((100.0, 0.0), lam=0.5)
        assert b.daemon.run is not None and b.daemon.run.battery is not None
        b.vehicle.faults.battery_drain_per_s = 0.03  # a failing cell: 3 % a second the current does not explain
        await until(lambda: b.daemon.state is State.ABORTED, 30.0, "the daemon to end the transport")
        assert b.daemon.reason.startswith("battery reserve:"), b.daemon.reason
        breach = b.log.named("battery.reserve")[0]
        assert breach["basis"] == "remaining charge" and breach["action"] == "land"
        assert breach["needed_wh"] > breach["available_wh"] and breach["used_wh"] > 0.0
        assert breach["remaining_m"] > 5.0 and b.north() < 95.0  # ended early, short of B
        await until(lambda: b.vehicle.mode is Mode.LAND, 10.0, "PX4 Land")
        alt = -b.vehicle.position_ned[2]
        await until(lambda: -b.vehicle.position_ned[2] < alt - 1.0, 10.0, "the vehicle to descend")
        summary = b.daemon.last_summary
        assert summary is not None and summary["outcome"].startswith("aborted: battery reserve")
        assert summary["battery"]["breach"]["basis"] == "remaining charge"
        assert b.log.tracebacks == 0
