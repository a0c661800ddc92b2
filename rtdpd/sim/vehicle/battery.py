"""The test vehicle's battery: the pack's charge and voltage under load, PX4's warning level for it
(BAT_*_THR) and the state PX4's battery failsafe keeps between control periods.

The failsafe's decisions (when to warn, Hold, Return or Land) are the commander's
(:mod:`rtdpd.sim.vehicle.commander`); this module holds only what they are made of.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from rtdpd.sim.vehicle import px4
from rtdpd.sim.vehicle.link import mavlink
from rtdpd.sim.vehicle.px4 import BatteryWarning, Mode

#: STATUSTEXT severity and PX4's advice for each battery warning level (commander/failsafe/framework.cpp).
BATTERY_WARNING_TEXT = {
    BatteryWarning.LOW: (mavlink.MAV_SEVERITY_WARNING, "return advised"),
    BatteryWarning.CRITICAL: (mavlink.MAV_SEVERITY_CRITICAL, "land now"),
    BatteryWarning.EMERGENCY: (mavlink.MAV_SEVERITY_EMERGENCY, "land immediately"),
}


@dataclass
class Battery:
    """A LiPo pack: 4.2 V a cell full, 3.5 V empty, linear in the state of charge, with a little sag."""

    cells: int
    capacity_mah: float
    soc: float = 1.0
    used_mah: float = 0.0
    current_a: float = 0.0

    def voltage(self) -> float:
        cell = 3.5 + 0.7 * max(0.0, min(1.0, self.soc))  # 4.2 V full, 3.5 V empty
        return self.cells * cell - 0.015 * self.current_a

    def draw(self, power_w: float, dt: float, extra_soc_per_s: float) -> None:
        """``power_w`` for ``dt`` seconds, plus a fault's ``extra_soc_per_s`` of charge lost."""
        v = max(self.voltage(), 1.0)
        self.current_a = power_w / v
        used = self.current_a * dt / 3.6  # mAh
        self.used_mah += used
        self.soc = max(0.0, self.soc - used / self.capacity_mah - extra_soc_per_s * dt)


def warning_level(battery: Battery, params: Mapping[str, px4.Param]) -> BatteryWarning:
    """PX4's battery warning for the pack's charge and BAT_LOW_THR, BAT_CRIT_THR, BAT_EMERGEN_THR."""
    return px4.battery_warning(
        battery.soc,
        float(params["BAT_LOW_THR"].value),
        float(params["BAT_CRIT_THR"].value),
        float(params["BAT_EMERGEN_THR"].value),
    )


@dataclass
class BatteryFailsafe:
    """PX4's battery failsafe (commander/failsafe): warnings latched per level, COM_LOW_BAT_ACT's action."""

    warned: BatteryWarning = BatteryWarning.NONE  # worst level announced since arming
    handled: BatteryWarning = BatteryWarning.NONE  # worst level acted on (or present at arming: no action)
    action: Mode | None = None  # RTL or LAND while the failsafe flies the vehicle
    delayed: Mode | None = None  # the action waiting for the COM_FAIL_ACT_T Hold to end
    hold_until_s: float = math.inf  # sim time that Hold ends

    @property
    def in_charge(self) -> bool:
        return self.action is not None or self.delayed is not None

    def stand_down(self) -> None:
        """A user's mode change takes over (PX4 allows it by mode switch); a worse level acts again."""
        self.action, self.delayed, self.hold_until_s = None, None, math.inf
