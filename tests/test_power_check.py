"""Power readings judged before they count (rtdpd.mission.power_check, rtdpd.service.power_watch):
the range from the airframe, PX4's own current, a lost sensor, and a serial sensor's garbage
through a pty. Fed sequences with their own times: no flight, no waiting on the clock."""

from __future__ import annotations

import dataclasses
import math
import os
import tty
from pathlib import Path

import pytest
from support import EventLog, until

from rtdpd.config import Config, PowerConfig, replace_in
from rtdpd.io.power import SerialPower, VirtualPower
from rtdpd.mission.power_check import PowerBounds, PowerCheck, watts
from rtdpd.planner import Planner, environment_from_config
from rtdpd.service.power_watch import PowerWatch

CFG = Config()
MODEL = Planner.from_config(CFG).model
RHO = environment_from_config(CFG).air_density_kgm3
BOUNDS = PowerBounds.from_model(MODEL, RHO, CFG.power)


def test_bounds_come_from_the_airframe_model() -> None:
    hover = MODEL.hover_power(RHO)
    assert BOUNDS.hover_w == pytest.approx(hover)
    assert BOUNDS.full_w == pytest.approx(hover * MODEL.max_thrust_ratio ** (MODEL.power_exponent / 2))
    assert BOUNDS.max_w == pytest.approx(1.5 * BOUNDS.full_w) and BOUNDS.min_air_w == pytest.approx(0.3 * hover)
    heavier = Planner.from_config(replace_in(CFG, "airframe", mass_kg=2 * CFG.airframe.mass_kg)).model
    assert PowerBounds.from_model(heavier, RHO, CFG.power).max_w > BOUNDS.max_w  # per airframe
    assert PowerBounds.from_model(MODEL, RHO, replace_in(CFG, "power", max_power_factor=3.0).power).max_w == (
        pytest.approx(2 * BOUNDS.max_w))  # fmt: skip
    assert watts(312.4) == "312 W" and watts(2400.0) == "2.4 kW" and watts(1e8) == "100 MW"


def test_a_reading_of_100x_the_current_is_rejected_naming_the_figure() -> None:
    """Issue 16: the serial sensor read 100 x the current (2,000 A); it counted as 54 Wh used."""
    check = PowerCheck(BOUNDS, CFG.power, compare_px4=True, started_s=0.0)
    v = 16.0
    amps = BOUNDS.hover_w / v  # an honest hover reading
    assert check.judge(1.0, v, amps, in_air=True, px4_current_a=amps).accepted
    bad = check.judge(1.1, v, 100 * amps, in_air=True, px4_current_a=amps)
    assert not bad.accepted and bad.kind == "range" and bad.reason is not None
    assert f"{100 * amps:.4g} A" in bad.reason and "power.max_power_factor" in bad.reason
    assert "full thrust" in bad.reason
    assert check.rejected == 1
    assert not check.judge(1.1, v, 100 * amps, in_air=True).accepted and check.rejected == 1  # the same reading
    huge = check.judge(1.2, 16.0, 6.25e6, in_air=False)  # garbage that parses: 100 MW
    assert not huge.accepted and "100 MW" in (huge.reason or "")


def test_a_reading_too_low_to_fly_is_rejected_only_in_the_air() -> None:
    check = PowerCheck(BOUNDS, CFG.power, compare_px4=False, started_s=0.0)
    assert check.judge(0.0, 16.0, 0.5, in_air=False).accepted  # disarmed on the ground
    assert check.judge(0.1, 16.0, 0.5, in_air=True).accepted  # a dip (the climb stopped): not yet
    assert check.judge(1.0, 16.0, 0.5, in_air=True).accepted
    low = check.judge(2.1, 16.0, 0.5, in_air=True)
    assert not low.accepted and "for 2.0 s" in (low.reason or "")
    assert not low.accepted and "in the air" in (low.reason or "") and "power.min_power_factor" in (low.reason or "")
    assert check.judge(2.2, 16.0, 40.0, in_air=True).accepted  # flying power again
    assert check.judge(2.3, 16.0, 0.5, in_air=True).accepted  # a new dip: the clock restarts
    assert check.judge(2.4, 16.0, None, in_air=True).accepted  # unknown current: nothing to judge, nothing counted


def test_a_current_apart_from_px4s_for_long_is_rejected() -> None:
    """Each PX4 sample (1 Hz here) against the sensor's reading nearest in time (10 Hz)."""
    check = PowerCheck(BOUNDS, CFG.power, compare_px4=True, started_s=0.0)
    amps = BOUNDS.hover_w / 16.0

    def feed(t0: float, t1: float, sensor_a: float, px4_a: float | None) -> list[bool]:
        """Sensor readings every 0.1 s over [t0, t1); PX4's sample once a second, on the second."""
        out = []
        for k in range(round((t1 - t0) * 10)):
            t = t0 + 0.1 * k
            px4_t = float(math.floor(t + 1e-9))
            out.append(check.judge(t, 16.0, sensor_a, in_air=True, px4_current_a=px4_a, px4_t_s=px4_t).accepted)
        return out

    assert all(feed(0.0, 2.0, amps, amps))  # agreed
    assert all(feed(2.0, 3.0, 2.5 * amps, amps))  # apart on one PX4 sample: a load step, not yet
    assert all(feed(3.0, 3.5, amps, amps))  # agreed again: the clock restarts
    assert all(feed(4.0, 6.0, 2.5 * amps, amps))  # apart on the samples of 4 s and 5 s: 1 s, not yet
    apart = check.judge(6.0, 16.0, 2.5 * amps, in_air=True, px4_current_a=amps, px4_t_s=6.0)
    assert not apart.accepted and apart.kind == "px4" and "power.px4_current_tolerance_a" in (apart.reason or "")
    assert "on 3 of PX4's readings over 2.0 s" in (apart.reason or "")
    assert not any(feed(6.1, 7.0, 2.5 * amps, amps))  # rejected until PX4 agrees again
    assert all(feed(7.0, 8.0, amps, amps))
    assert all(feed(8.0, 12.0, 2.5 * amps, None))  # PX4 reports no current (-1): no say
    stale = PowerCheck(BOUNDS, CFG.power, compare_px4=True, started_s=0.0)  # PX4's sample far from any reading
    assert stale.judge(10.0, 16.0, 2.5 * amps, in_air=True, px4_current_a=amps, px4_t_s=2.0).accepted
    own = PowerCheck(BOUNDS, CFG.power, compare_px4=False, started_s=0.0)  # the sensor is PX4's BATTERY_STATUS
    for t in range(10):
        assert own.judge(t, 16.0, 2.5 * amps, in_air=True, px4_current_a=amps, px4_t_s=t).accepted


def test_a_silent_sensor_is_lost_after_stale_after_s() -> None:
    check = PowerCheck(BOUNDS, CFG.power, compare_px4=False, started_s=10.0)
    assert check.stale(14.0, None) is None  # starting up
    lost = check.stale(16.0, None)
    assert lost is not None and "no reading yet" in (lost.reason or "") and lost.kind == "stale"
    assert check.stale(20.0, 16.0) is None
    lost = check.stale(22.5, 16.0)
    assert lost is not None and "no reading for 6.5 s (power.stale_after_s 5 s)" in (lost.reason or "")


async def test_the_watch_warns_marks_and_recovers_on_a_virtual_sensor() -> None:
    sensor = VirtualPower(PowerConfig(backend="virtual"))
    journal = EventLog(echo=False)
    watch = PowerWatch(sensor, replace_in(CFG, "power", backend="virtual"), MODEL, RHO, journal, now_s=0.0)
    amps = BOUNDS.hover_w / 16.0
    assert watch.tick(0.05, in_air=False, px4_current_a=None) is None and watch.problem is None  # none yet
    sensor.feed(16.0, amps, t_s=0.1)
    assert watch.tick(0.1, in_air=True, px4_current_a=None) is not None and watch.problem is None
    for k in range(5):  # five readings of 100 x the current
        sensor.feed(16.0, 100 * amps, t_s=0.2 + 0.1 * k)
        assert watch.tick(0.2 + 0.1 * k, in_air=True, px4_current_a=None) is None and watch.accepted() is None
        watch.tick(0.25 + 0.1 * k, in_air=True, px4_current_a=None)  # a second tick on the same reading
    warned = journal.named("power.implausible")
    assert len(warned) == 1 and "rejected" in warned[0]["reason"]  # once, not per reading
    marks = watch.take_marks()
    assert len(marks) == 5 and all(m.startswith("power rejected: power sensor reads") for m in marks)
    status = watch.status()
    assert status["ok"] is False and status["rejected_readings"] == 5 and "full thrust" in status["problem"]
    for k in range(70):  # good again for 7 s: the trouble clears, in the journal too
        sensor.feed(16.0, amps, t_s=1.0 + 0.1 * k)
        assert watch.tick(1.0 + 0.1 * k, in_air=True, px4_current_a=None) is not None
    assert watch.problem is None and journal.named("power.plausible")
    sensor.go_silent()  # vanishes
    assert watch.tick(14.0, in_air=True, px4_current_a=None) is None
    lost = journal.named("power.lost")
    assert lost and "no reading for 6.1 s" in lost[0]["reason"] and journal.entries[-1][1] == "warning"
    assert watch.status()["problem"] == lost[0]["reason"]


async def test_a_serial_sensor_sending_garbage_then_vanishing(tmp_path: Path) -> None:
    """Issue 16: a 100 MW reading was logged and the sensor's loss went unsaid (journal and status)."""
    master, slave = os.openpty()
    tty.setraw(slave)
    link = tmp_path / "ttyUSB0"
    link.symlink_to(os.ttyname(slave))
    cfg = replace_in(CFG, "power", backend="serial", port=str(link))
    sensor = SerialPower(dataclasses.replace(cfg.power))
    journal = EventLog(echo=False)
    await sensor.open()
    try:
        watch = PowerWatch(sensor, cfg, MODEL, RHO, journal, now_s=0.0)
        os.write(master, b"16.0,20.0\n\x00\xff#@!garbage\n16.0,6250000\n")
        await until(
            lambda: sensor.latest is not None and sensor.latest.current_a == 6250000.0,
            5.0,
            "the 100 MW line",
            period_s=0.01,
        )
        t = sensor.latest.t_s if sensor.latest is not None else 0.0
        assert watch.tick(t, in_air=True, px4_current_a=None) is None  # 100 MW: rejected, not counted
        garbage = journal.named("power.garbage")
        assert garbage and garbage[0]["bad_lines"] == 1 and "garbage" in garbage[0]["error"]  # by name
        implausible = journal.named("power.implausible")
        assert implausible and "100 MW" in implausible[0]["reason"]
        assert watch.take_marks() == [f"power rejected: {implausible[0]['reason']}"]
        os.close(master)  # unplugged: nothing more
        assert watch.tick(t + 6.0, in_air=True, px4_current_a=None) is None  # simulated: 6 s later
        lost = journal.named("power.lost")
        assert lost and "no reading for 6.0 s" in lost[0]["reason"]
        assert watch.status()["ok"] is False and "power sensor lost" in watch.status()["problem"]
    finally:
        await sensor.close()
        os.close(slave)
