"""Energy you can trust, end to end in one short flight in simulated time: a serial power
sensor that reads 100 x the current, then sends garbage, then is unplugged; and a goal moved
to 4,500 m on the way. The tight budget (issue 16 ended a mission 15 ms into its transport) is
at unit level (tests/test_energy_budget.py) and in tools/fault_matrix.py: flown in real time, a
loaded computer's late telemetry inflates the model's count past a 0.09 Wh spare."""

from __future__ import annotations

from pathlib import Path

from fault_scenarios import Bench
from faults_energy import BOTH_NUMBERS, PtyPowerSensor, serial_overrides
from support import until
from support.bench import simulated_time

from rtdpd.io.flightlog import read_flight_log
from rtdpd.service.status_text import format_status


@simulated_time  # the pty's far end writes on the loop's clock; the daemon's reader thread reads it
async def test_a_bad_power_sensor_and_a_goal_beyond_the_battery(tmp_path: Path) -> None:
    sensor = PtyPowerSensor(tmp_path, scale=100.0)
    overrides = serial_overrides(sensor)  # the 74 Wh pack: 59 Wh above the reserve
    try:
        async with Bench(tmp_path, overrides=overrides) as b:
            sensor.start(b.vehicle)
            reply = await b.request({"cmd": "mission.start", "lambda": 0.5, "goal": [150, 0], "takeoff": True})
            assert reply.get("ok"), reply
            assert b.log.named("battery.check")[0]["suffices"]
            await until(lambda: b.north() > 20.0 or not b.daemon.sm.active, 40.0, "20 m flown")
            assert b.daemon.sm.active, b.daemon.reason  # not ended when its transport began
            # 100 x the current: rejected, named in status, never counted.
            status = (await b.request({"cmd": "status"}))["status"]
            assert "full thrust" in str(status["power_error"]) and status["power_check"]["rejected_readings"] > 0
            assert "power: power sensor reads" in format_status(status)
            # The goal moved beyond the battery: refused with both numbers; the mission flies on.
            moved = await b.request({"cmd": "mission.goal", "goal": [4500, 0]})
            got = BOTH_NUMBERS.search(str(moved.get("error")))
            assert moved.get("ok") is False and got is not None, moved
            assert float(got.group(1)) > float(got.group(2))
            # Garbage, then gone: named, then a warning in the journal and in status.
            sensor.mode = "garbage"
            await until(lambda: bool(b.log.named("power.garbage")), 5.0, "the garbage to be named")
            sensor.unplug()
            await until(lambda: bool(b.log.named("power.lost")) or not b.daemon.sm.active, 10.0, "the loss")
            lost = b.log.named("power.lost")
            assert lost and "no reading for" in lost[0]["reason"]
            assert "power sensor lost" in str(b.daemon.status()["power_error"])
            await until(lambda: not b.daemon.sm.active, 40.0, "the mission to end")
            summary = b.daemon.last_summary or {}
            assert summary.get("arrived") is True, summary.get("outcome")
            assert abs(b.north() - 150.0) < 1.0
            assert not b.log.named("battery.reserve")
            assert summary["energy_source"].startswith("predicted")  # the rejected readings never counted
            assert "does not match power.line_format" in b.log.named("power.garbage")[0]["error"]
            log = read_flight_log(b.daemon.last_log_path)
            marked = [e for e in log["event"] if isinstance(e, str) and e.startswith("power rejected: ")]
            assert marked and any("100 MW" in e for e in marked)
            bound = b.daemon._power_watch.check.bounds.max_w  # type: ignore[union-attr]
            assert max((p for p in log["power_w"] if p is not None), default=0.0) < bound
            assert b.log.tracebacks == 0
    finally:
        sensor.close()
