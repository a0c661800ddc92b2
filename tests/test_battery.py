"""Will the battery suffice? The test vehicle refuses, then drains, through the real MAVSDK."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import pytest
from fault_scenarios import Bench
from support import until
from support.bench import simulated_time

from rtdpd.service.daemon import State
from rtdpd.sim.vehicle import Mode, TestVehicle

NUMBERS = re.compile(r"needs (\d+\.\d) Wh .* the battery has (\d+\.\d) Wh above the 20 % reserve")


@simulated_time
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
        # A charge nobody reports (PX4 SITL's -1, no sensor): refused, naming the key that turns the check off.
        snapshot = b.daemon.link.snapshot
        b.daemon.link.snapshot = lambda *a: dataclasses.replace(snapshot(*a), battery_pct=None)  # type: ignore[method-assign]
        b.daemon._power_watch.accepted = lambda *a: None  # type: ignore[method-assign,union-attr]
        reply = await b.request({"cmd": "mission.start", "lambda": 0.5, "goal": [10, 0], "takeoff": True})
        assert reply["ok"] is False and "remaining charge is unknown" in reply["error"]
        assert "battery.enabled: false" in reply["error"] and b.daemon.state is State.IDLE


def _half_charged(v: TestVehicle) -> None:
    v._battery.soc = 0.45  # accepted: 25 % of 74 Wh above the reserve, a few Wh needed


@pytest.mark.parametrize("action", ["land", "return"])
@simulated_time
async def test_a_battery_drained_in_flight_ends_the_transport_with_the_action(tmp_path: Path, action: str) -> None:
    async with Bench(tmp_path, overrides={"battery": {"action": action}}, vehicle_setup=_half_charged) as b:
        await b.start((100.0, 0.0), lam=0.5)
        assert b.daemon.run is not None and b.daemon.run.battery is not None
        check = b.daemon.status()["battery_check"]  # what `rtdpd status` shows of it
        assert check["predicted"]["total_wh"] > 0 and check["start_available_wh"] > 0 and check["breach"] is None
        b.vehicle.faults.battery_drain_per_s = 0.03  # a failing cell: 3 % a second the current does not explain
        await until(lambda: b.daemon.state is State.ABORTED, 30.0, "the daemon to end the transport")
        assert b.daemon.reason.startswith("battery reserve:"), b.daemon.reason
        breach = b.log.named("battery.reserve")[0]
        assert breach["basis"] == "remaining charge" and breach["action"] == action
        assert breach["needed_wh"] > breach["available_wh"] and breach["used_wh"] > 0.0
        assert breach["remaining_m"] > 5.0 and b.north() < 95.0  # ended early, short of B
        if action == "land":
            await until(lambda: b.vehicle.mode is Mode.LAND, 10.0, "PX4 Land")
            alt = -b.vehicle.position_ned[2]
            await until(lambda: -b.vehicle.position_ned[2] < alt - 1.0, 10.0, "the vehicle to descend")
        else:
            await until(lambda: b.vehicle.mode is Mode.RTL, 10.0, "PX4 Return")
            north = b.north()
            await until(lambda: b.north() < north - 5.0, 20.0, "the vehicle to fly home")
        summary = b.daemon.last_summary
        assert summary is not None and summary["outcome"].startswith("aborted: battery reserve")
        assert summary["battery"]["breach"]["basis"] == "remaining charge"
        assert b.log.tracebacks == 0
