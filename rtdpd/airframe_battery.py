"""An airframe file's battery: now :mod:`rtdpd.config.airframe_battery` (this name keeps old imports working)."""

from rtdpd.config.airframe_battery import AIRFRAME_BATTERY_KEYS, NOMINAL_CELL_V, pack_mah, with_battery

__all__ = ["AIRFRAME_BATTERY_KEYS", "NOMINAL_CELL_V", "pack_mah", "with_battery"]
