"""Power-sensor backends: line parsing and energy, the serial sensor through a pty, MAVLink's
BATTERY_STATUS through the test vehicle, the virtual sensor the daemon's tests use, and none."""

from __future__ import annotations

import dataclasses
import math
import os
import tty
from pathlib import Path

import pytest
from support import free_udp_port, until
from vehicle_flows import connect

from rtdpd.config import Config, PowerConfig
from rtdpd.errors import DeviceError
from rtdpd.io.power import (
    EnergyCounter,
    MavlinkPower,
    NoPower,
    PowerSensorError,
    SerialPower,
    VirtualPower,
    clean,
    line_parser,
    open_power,
)
from rtdpd.sim.vehicle import TestVehicle


def test_power_lines_and_energy() -> None:
    parse = line_parser("{voltage},{current}")
    assert parse("16.4,12.5") == (16.4, 12.5)
    assert line_parser("V={voltage} A={current} {_}")("V=15.9 A=3 t=12") == (15.9, 3.0)
    with pytest.raises(PowerSensorError, match="'garbage' does not match"):
        parse("garbage")
    with pytest.raises(PowerSensorError, match="must contain"):
        line_parser("{voltage}")
    assert issubclass(PowerSensorError, DeviceError)
    assert clean(16.2, -1.0, 0.0).current_a is None and clean(16.2, -1.0, 0.0).power_w is None  # SITL's unknown
    assert clean(16.2, math.nan, 0.0).power_w is None
    counter = EnergyCounter(max_gap_s=1.0)
    for t in (0.0, 0.1, 0.2):
        counter.add(clean(16.0, 10.0, t))
    counter.add(clean(16.0, -1.0, 0.3))  # unknown breaks the run
    counter.add(clean(16.0, 10.0, 5.0))  # after a gap: a new start, nothing bridged
    assert counter.energy_j == pytest.approx(160.0 * 0.2) and counter.covered_s == pytest.approx(0.2)


def test_remaining_percent_is_0_to_100_or_unknown() -> None:
    assert clean(16.0, 1.0, 0.0, 55.0).remaining_pct == 55.0
    assert clean(16.0, 1.0, 0.0, -1.0).remaining_pct is None  # MAVLink's "not known"
    assert clean(16.0, 1.0, 0.0, math.nan).remaining_pct is None
    assert clean(16.0, 1.0, 0.0, 101.0).remaining_pct is None
    assert clean(16.0, 1.0, 0.0).remaining_pct is None


async def test_serial_power_sensor_through_a_pty(tmp_path: Path) -> None:
    master, slave = os.openpty()
    tty.setraw(slave)
    link = tmp_path / "ttyUSB0"
    link.symlink_to(os.ttyname(slave))
    sensor = SerialPower(dataclasses.replace(PowerConfig(), backend="serial", port=str(link)))
    assert not sensor.health().ok
    await sensor.open()  # the port is open when this returns: nothing written is missed
    try:
        os.write(master, b"16.4,12.5\ngarbage\n16.3,-1\n")
        await until(lambda: sensor.latest is not None and sensor.latest.voltage_v == 16.3, 10.0, "the third line")
        assert sensor.bad_lines == 1 and "'garbage' does not match" in (sensor.last_error or "")
        latest = sensor.latest
        assert latest is not None and latest.current_a is None  # -1: unknown, not negative power
        assert sensor.health(now=latest.t_s).ok  # the newest line was good
        assert sensor.fresh(now=latest.t_s + 1.0) is latest and sensor.fresh(now=latest.t_s + 6.0) is None
        os.close(master)  # unplugged
        await until(lambda: "ttyUSB0" in (sensor.last_error or ""), 10.0, "the unplug to be noticed")
        assert not sensor.health().ok
    finally:
        await sensor.close()
        os.close(slave)


async def test_serial_power_open_fails_but_start_keeps_trying(tmp_path: Path) -> None:
    cfg = dataclasses.replace(PowerConfig(), backend="serial", port=str(tmp_path / "ttyUSB9"))
    sensor = open_power(cfg)
    assert isinstance(sensor, SerialPower)
    with pytest.raises(PowerSensorError, match=r"cannot open power sensor .*ttyUSB9.*is it plugged in \(power.port\)"):
        await sensor.open()
    await sensor.close()
    sensor = SerialPower(cfg)
    await sensor.start()  # the old best-effort path: never raises, the reader retries
    try:
        await until(lambda: "ttyUSB9" in (sensor.last_error or ""), 10.0, "the failed open to be recorded")
        assert not sensor.health().ok and sensor.latest is None
    finally:
        await sensor.close()
    with pytest.raises(PowerSensorError, match=r"power\.port"):
        SerialPower(PowerConfig(backend="serial"))


async def test_virtual_power_feeds_constants_and_goes_stale() -> None:
    sensor = open_power(PowerConfig(backend="virtual"))
    assert isinstance(sensor, VirtualPower)
    await sensor.open()
    assert sensor.latest is None and not sensor.health().ok
    sample = sensor.feed(16.2, 10.0, 80.0, t_s=100.0)
    assert sample is not None and sensor.latest is sample
    assert (sample.power_w, sample.remaining_pct, sample.age_s(now=101.5)) == (162.0, 80.0, 1.5)
    assert sensor.health(now=101.0).ok and sensor.fresh(now=101.0) is sample
    stale = sensor.health(now=110.0)  # silent for longer than stale_after_s
    assert not stale.ok and stale.error == "power sensor virtual: no reading for 10.0 s" and stale.error_at_s == 105.0
    assert sensor.fresh(now=110.0) is None and sensor.latest is sample  # latest stays, however old
    sensor.go_silent()
    assert sensor.feed(15.0, 1.0) is None and sensor.latest is sample  # a silent sensor delivers nothing
    sensor.resume()
    sensor.constant(15.8, 20.0)
    first, second = sensor.latest, sensor.latest
    assert first is not None and second is not None and second.t_s >= first.t_s and second.power_w == 316.0
    assert sensor.health().ok and sensor.readings == 3
    sensor.go_silent()
    assert sensor.latest is second  # no more readings: it ages
    sensor.fail("shunt open")
    assert sensor.health().error == "power sensor virtual: shunt open"
    await sensor.close()
    constant = VirtualPower(voltage_v=16.0, current_a=-1.0)  # SITL-like: current unknown
    assert constant.latest is not None and constant.latest.power_w is None


async def test_no_power_is_healthy_and_never_stale() -> None:
    sensor = open_power(PowerConfig(backend="none"))
    assert isinstance(sensor, NoPower)
    await sensor.start()
    assert sensor.latest is None and sensor.fresh() is None and sensor.health(now=1e9).ok
    await sensor.close()
    with pytest.raises(PowerSensorError, match="needs a connected vehicle"):
        open_power(PowerConfig(backend="mavlink"))


@pytest.mark.realtime
async def test_mavlink_power_through_the_test_vehicle() -> None:
    port = free_udp_port()
    with TestVehicle(Config(), f"127.0.0.1:{port}", warmup_s=0.2):
        async with connect(f"udpin://127.0.0.1:{port}") as drone:
            sensor = open_power(PowerConfig(backend="mavlink"), drone.telemetry)
            assert isinstance(sensor, MavlinkPower)
            await sensor.start()
            try:
                await until(lambda: sensor.latest is not None, 10.0, "a BATTERY_STATUS")
                sample = sensor.latest
                assert sample is not None and sample.voltage_v == pytest.approx(16.8, abs=0.5)
                assert sample.current_a is None  # the vehicle reports -1, as SITL does
                # MAVSDK 4.x reports 0..100 (1.x: 0..1); a full pack must not read as 1 %.
                assert sample.remaining_pct is not None and 50.0 < sample.remaining_pct <= 100.0
                assert sensor.health().ok
            finally:
                await sensor.close()
