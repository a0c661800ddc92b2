"""Issue 16, item 6 (energy you can trust): its fault rows, flown against the test vehicle
through the real MAVSDK. ``tools/fault_matrix.py`` flies them; the suite covers each at unit
level (SIMULATED_IN_SUITE) and flies all four at once in ``test_energy_trust.py``.

The serial power sensor's far end is a pty (as tests/test_devices.py): one line per 0.1 s
(on the loop's clock in simulated time) from the test vehicle's own battery (its voltage and current), scaled, or
garbage, or nothing (unplugged).
"""

from __future__ import annotations

import asyncio
import contextlib
import fcntl
import math
import os
import re
import struct
import termios
import threading
import time
import tty
from pathlib import Path
from typing import Any

from fault_scenarios import Bench, FaultResult, Scenario, bench_config
from support import until
from support.bench import in_virtual_time

from rtdpd import clock
from rtdpd.io.flightlog import read_flight_log
from rtdpd.mission.energy_budget import VerticalSpeeds, predict_mission
from rtdpd.service.state import State
from rtdpd.sim.vehicle import TestVehicle

TAKEOFF_M = 5.0
BOTH_NUMBERS = re.compile(r"needs (\d+\.\d) Wh .*the battery had (\d+\.\d) Wh above")


class PtyPowerSensor:
    """The serial power sensor's far end: ``mode`` is ``scaled`` (the vehicle's current x
    ``scale``), ``garbage`` (a burst of junk lines and one 100 MW reading, then scaled again)
    or ``gone`` (the pty closed: unplugged).

    One line per 0.1 s: on the loop's clock in simulated time (a task of the virtual loop: the
    daemon's reader thread sees each line at its simulated moment), else from a thread paced by
    the wall clock, as a real sensor is."""

    PERIOD_S = 0.1

    def __init__(self, tmp: Path, scale: float = 1.0) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.path = tmp / "ttyPOWER0"
        self.path.symlink_to(os.ttyname(self.slave))
        self.scale = scale
        self.mode = "scaled"
        self.vehicle: TestVehicle | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="pty-power", daemon=True)
        self._task: asyncio.Task[None] | None = None

    def start(self, vehicle: TestVehicle) -> None:
        self.vehicle = vehicle
        if in_virtual_time():
            self._task = asyncio.get_running_loop().create_task(self._paced_by_the_loop())
        else:
            self._thread.start()

    def _write_one(self) -> bool:
        """One line as the mode says; False once the pty is gone."""
        v = self.vehicle
        if v is None or self.mode == "gone":
            return True
        battery = v._battery
        line = f"{battery.voltage():.3f},{battery.current_a * self.scale:.3f}\n".encode()
        if self.mode == "garbage":
            line = b"V=16.0 A=\n\x00\xff\xfe#!%garbage\n16.0,6250000\n"
            self.mode = "scaled"
        try:
            os.write(self.master, line)
        except OSError:
            return False
        return True

    def _run(self) -> None:
        while not self._stop.wait(self.PERIOD_S):
            if not self._write_one():
                return

    async def _paced_by_the_loop(self) -> None:
        while self._write_one():
            await self._read_by_the_daemon()
            await asyncio.sleep(self.PERIOD_S)

    async def _read_by_the_daemon(self, handled_wall_s: float = 0.005, bound_wall_s: float = 1.0) -> None:
        """Hold the simulated clock (stay ready: the virtual loop jumps only when nothing is) until
        the daemon's reader thread has taken what was written, and a moment longer to judge it:
        each line is then the latest reading at one of the daemon's ticks, as on a wire at 10 Hz.
        (Wall-clock pacing of the thread, never asserted on; bounded.)"""
        t0 = time.monotonic()
        while time.monotonic() - t0 < bound_wall_s and self._unread() > 0:
            await asyncio.sleep(0)
        t1 = time.monotonic()
        while time.monotonic() - t1 < handled_wall_s:
            await asyncio.sleep(0)

    def _unread(self) -> int:
        try:
            raw = fcntl.ioctl(self.slave, termios.FIONREAD, b"\0\0\0\0")
        except OSError:
            return 0
        return int(struct.unpack("i", raw)[0])

    def unplug(self) -> None:
        self.mode = "gone"
        os.close(self.master)

    def close(self) -> None:
        self._stop.set()
        if self._task is not None:
            self._task.cancel()
        if self._thread.is_alive():
            self._thread.join(1.0)
        for fd in (self.master, self.slave):
            with contextlib.suppress(OSError):
                os.close(fd)


def tight_capacity_wh(tmp: Path, distance_m: float, slack_wh: float) -> float:
    """battery.capacity_wh for a full pack that leaves ``slack_wh`` above the start's need (as
    the daemon predicts it: the test vehicle's PX4 climbs at 3 m/s)."""
    cfg = bench_config(tmp, 1)
    speeds = VerticalSpeeds.from_config(cfg, {"MPC_TKO_SPEED": 3.0})
    pred = predict_mission(cfg, 0.5, distance_m, altitude_m=TAKEOFF_M, takeoff=True, speeds=speeds)
    return (pred.total_j * cfg.battery.check_margin / 3600.0 + slack_wh) / (1.0 - cfg.battery.reserve_pct / 100.0)


def serial_overrides(sensor: PtyPowerSensor) -> dict[str, dict[str, Any]]:
    return {"power": {"backend": "serial", "port": str(sensor.path)}}


async def _flown(b: Bench, timeout_s: float = 60.0) -> dict[str, Any]:
    await until(lambda: not b.daemon.sm.active, timeout_s, "the mission to end")
    return b.daemon.last_summary or {}


async def goal_beyond_battery(tmp: Path) -> FaultResult:
    """Goal moved in flight to 4,500 m with a 20 Wh pack."""
    small = {"battery": {"capacity_wh": 20.0}, "vehicle": {"battery_capacity_mah": 1350.0}}
    async with Bench(tmp, overrides=small) as b:
        await b.start((100.0, 0.0), lam=0.5)
        await until(lambda: b.north() > 30.0, 30.0, "30 m flown")
        reply = await b.request({"cmd": "mission.goal", "goal": [4500, 0]})
        summary = await _flown(b)
        got = BOTH_NUMBERS.search(str(reply.get("error")))
        past = b.north() - 100.0
        return FaultResult(
            "goal moved in flight to 4,500 m with a 20 Wh pack",
            "refused with both numbers (needed, available); the mission flies on to the old B",
            f"reply {reply}; {summary.get('outcome')}",
            "distance past the old B (m)",
            round(past, 2),
            passed=reply.get("ok") is False
            and got is not None
            and float(got.group(1)) > float(got.group(2))
            and summary.get("arrived") is True
            and abs(past) < 1.0
            and not b.log.named("battery.reserve"),
        )


async def sensor_reads_100x(tmp: Path) -> FaultResult:
    """The serial power sensor reads 100 x the current."""
    sensor = PtyPowerSensor(tmp, scale=100.0)
    try:
        async with Bench(tmp, overrides=serial_overrides(sensor)) as b:
            sensor.start(b.vehicle)
            await b.start((100.0, 0.0), lam=0.5)
            await until(lambda: b.north() > 20.0, 30.0, "20 m flown")
            status = b.daemon.status()
            summary = await _flown(b)
            log = read_flight_log(b.daemon.last_log_path)
            marked = [e for e in log["event"] if isinstance(e, str) and e.startswith("power rejected")]
            top = max((p for p in log["power_w"] if p is not None), default=0.0)
            warned = b.log.named("power.implausible")
            past = b.north() - 100.0
            return FaultResult(
                "serial power sensor reads 100 x the current",
                "readings rejected as implausible (named in journal and status, marked in the log), never "
                "counted; no battery action; the mission reaches B",
                f"{summary.get('outcome')}; {len(warned)} warnings, {len(marked)} rows marked; status power: "
                f"{status.get('power_error')}; energy source {summary.get('energy_source')}",
                "distance from B at the end (m)",
                round(past, 2),
                passed=summary.get("arrived") is True
                and abs(past) < 1.0
                and bool(warned)
                and "full thrust" in str(status.get("power_error"))
                and bool(marked)
                and top < b.daemon._power_watch.check.bounds.max_w  # type: ignore[union-attr]
                and not b.log.named("battery.reserve"),
            )
    finally:
        sensor.close()


async def sensor_garbage_then_gone(tmp: Path) -> FaultResult:
    """The power sensor sends garbage (and one 100 MW reading), then vanishes."""
    sensor = PtyPowerSensor(tmp)
    try:
        async with Bench(tmp, overrides=serial_overrides(sensor)) as b:
            sensor.start(b.vehicle)
            await b.start((100.0, 0.0), lam=0.5)
            await until(lambda: b.north() > 15.0, 30.0, "15 m flown")
            sensor.mode = "garbage"
            await until(lambda: bool(b.log.named("power.garbage")), 5.0, "the garbage to be named")
            await until(lambda: bool(b.log.named("power.implausible")), 5.0, "the 100 MW reading to be rejected")
            sensor.unplug()
            t_gone = clock.now()
            await until(lambda: bool(b.log.named("power.lost")), 10.0, "the loss to be warned")
            lost_after = clock.now() - t_gone
            status = b.daemon.status()
            summary = await _flown(b)
            log = read_flight_log(b.daemon.last_log_path)
            top = max((p for p in log["power_w"] if p is not None), default=0.0)
            garbage = b.log.named("power.garbage")
            return FaultResult(
                "power sensor sends garbage, then vanishes",
                "garbage named in the journal, the 100 MW reading rejected (never logged as power), the loss a "
                "warning in journal and status; the mission reaches B on the model's energy",
                f"{summary.get('outcome')}; garbage: {garbage[:1]}; lost: {b.log.named('power.lost')[:1]}; "
                f"status power: {status.get('power_error')}; top logged power {top:.0f} W",
                "highest power in the flight log (W)",
                round(top, 1),
                passed=summary.get("arrived") is True
                and bool(garbage)
                and "does not match power.line_format" in str(garbage[0].get("error"))
                and top < 1e4
                and "power sensor lost" in str(status.get("power_error"))
                and lost_after < 10.0,
                details={"loss_warned_after_s_wall": round(lost_after, 1)},
            )
    finally:
        sensor.close()


async def tight_budget(tmp: Path) -> FaultResult:
    """A mission accepted with 0.09 Wh to spare."""
    cap = tight_capacity_wh(tmp, 150.0, 0.09)
    async with Bench(tmp, overrides={"battery": {"capacity_wh": cap}}) as b:
        reply = await b.request({"cmd": "mission.start", "lambda": 0.5, "goal": [150, 0], "takeoff": True})
        summary = await _flown(b, 90.0)
        check = (b.log.named("battery.check") or [{}])[0]
        spare = round(check.get("available_wh", math.nan) - check.get("needed_wh", math.nan), 2)
        return FaultResult(
            "a mission accepted with only a few hundredths of a Wh to spare",
            "accepted and flown to B: the in-flight test at the transport's start is the start test",
            f"{reply}; {check.get('needed_wh')} Wh needed, {check.get('available_wh')} Wh available; "
            f"{summary.get('outcome')}; reserve breaches {b.log.named('battery.reserve')}",
            "Wh to spare at the start",
            spare,
            passed=reply.get("ok") is True
            and 0.0 <= spare <= 0.3
            and summary.get("arrived") is True
            and not b.log.named("battery.reserve")
            and b.daemon.state is not State.ABORTED,
        )


SCENARIOS: dict[str, Scenario] = {
    "energy_goal_beyond_battery": goal_beyond_battery,
    "energy_sensor_100x": sensor_reads_100x,
    "energy_sensor_garbage_then_gone": sensor_garbage_then_gone,
    "energy_tight_budget": tight_budget,
}

_BUDGET, _POWER = "test_energy_budget.py::", "test_power_check.py::"
SIMULATED_IN_SUITE: dict[str, str] = {
    "energy_goal_beyond_battery": _BUDGET + "test_a_goal_moved_beyond_the_battery_is_refused_with_both_numbers",
    "energy_sensor_100x": _POWER + "test_a_reading_of_100x_the_current_is_rejected_naming_the_figure",
    "energy_sensor_garbage_then_gone": _POWER + "test_a_serial_sensor_sending_garbage_then_vanishing",
    "energy_tight_budget": _BUDGET + "test_a_mission_the_start_accepts_is_not_ended_when_its_transport_begins",
}
