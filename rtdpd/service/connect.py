"""What ``Daemon.start`` learns from the vehicle before the first mission: its identity, PX4's
velocity gains and limits (the plan and the set-points are bounded by them), the gripper and
the power sensor."""

from __future__ import annotations

import asyncio
import dataclasses
from typing import TYPE_CHECKING

from rtdpd import clock
from rtdpd.errors import DeviceError
from rtdpd.io.gripper import open_gripper
from rtdpd.io.power import open_power
from rtdpd.mission import MissionSettings
from rtdpd.planner import Planner, environment_from_config
from rtdpd.service.power_watch import PowerWatch
from rtdpd.service.px4_limits import read_px4_limits

if TYPE_CHECKING:
    from rtdpd.service.daemon import Daemon


async def identify(d: Daemon) -> None:
    """The journal's line on the vehicle: PX4's firmware version and the vehicle type (bounded)."""
    info = d.vehicle_info = await d._identity.read()
    d.log("vehicle.identified", level="info" if info.firmware else "warning", firmware=info.firmware,
          autopilot=info.autopilot, vehicle=info.vehicle, system_id=d.link.system_id,
          **({"error": info.error} if info.error else {}))  # fmt: skip


async def watch_autopilot_clock(d: Daemon) -> None:
    """PX4's boot clock for the flight log (see AutopilotClock); a log without it still flies."""
    try:
        await d.link.watch_autopilot_clock(d.autopilot_clock.observe)
    except Exception as exc:
        d.log("flightlog.no_autopilot_time", level="warning", error=str(exc))


async def read_velocity_gains(d: Daemon) -> None:
    """The mission leads PX4's velocity loop (mission/response.py): with the gains this PX4 has."""
    names = ("MPC_XY_VEL_P_ACC", "MPC_XY_VEL_I_ACC", "MPC_XY_VEL_D_ACC")
    got = await d.link.read_floats(names)
    base = d._settings.px4
    assert base is not None
    gains = dataclasses.replace(base, p=got.get(names[0], base.p), i=got.get(names[1], base.i),
                                d=got.get(names[2], base.d))  # fmt: skip
    if gains.p <= 0.0:
        gains = dataclasses.replace(gains, p=base.p)
    d._settings = dataclasses.replace(d._settings, px4=gains)
    missing = [n for n in names if n not in got]
    if missing:
        d.log("link.px4_gains", level="warning", missing=missing, using="px4 section of the config")
    else:
        d.log("link.px4_gains", **got)


async def apply_px4_limits(d: Daemon) -> None:
    """PX4's speed, acceleration, tilt and climb limits bound the plan and the set-points
    (rtdpd/mission/limits.py): the config, planner and mission settings are rebuilt within them."""
    reading = await read_px4_limits(d.link, d.cfg, d.log)
    d.px4_limits = reading
    if reading.config != d.cfg:
        d.cfg = reading.config
        planner = d._planner = Planner.from_config(d.cfg)
        env = d._env = environment_from_config(d.cfg)
        await asyncio.to_thread(planner.tables, env)
    d._settings = dataclasses.replace(MissionSettings.from_config(d.cfg, "px4"), px4=d._settings.px4)


async def open_devices(d: Daemon) -> None:
    cfg = d.cfg
    gripper = d.gripper = open_gripper(cfg.gripper, d.link.system)
    if cfg.gripper.backend != "none":
        # "A serial gripper is opened and asked its status when the daemon starts."
        try:
            async with asyncio.timeout(gripper.open_timeout_s + 1.0):
                await gripper.open()
        except (DeviceError, TimeoutError) as exc:
            d.gripper_error = str(exc) or "no answer"
            d.log("gripper.unavailable", level="error", error=d.gripper_error)
    power = d._power = open_power(cfg.power, d.link.battery_source())
    await power.start()  # never raises: a missing sensor shows in status, the flight uses the model
    if d._planner is not None and d._env is not None:
        d._power_watch = PowerWatch(power, cfg, d._planner.model, d._env.air_density_kgm3, d.log,
                                    now_s=clock.now())  # fmt: skip
